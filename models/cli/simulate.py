"""``hhmm simulate``: a labelled dataset from the synthetic world (optionally rendered
and tracked), or, with ``--spec``, from any ``kind: hhmm`` spec's generative model."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from dbn import Progress  # the engine's bar: one look for every bar of the CLI
from tracking.pipeline import render_and_track, rig_calibration, write_named_recording

from .common import EXIT_OK, BadInput, _bar, log
from .outputs import (
    give_user_mode,
    refuse_inputs,
)


def _in_workers(fn, items: list[tuple], jobs: int, bar: Progress) -> list:
    """``fn(*item)`` for every item, on ``jobs`` processes, in order, with a bar."""
    if jobs <= 1 or len(items) <= 1:
        out = []
        for item in items:
            out.append(fn(*item))
            bar.update(1, str(item[0]))
        return out
    import concurrent.futures as cf

    pool = cf.ProcessPoolExecutor(max_workers=jobs)
    try:
        futures = [pool.submit(fn, *item) for item in items]
        results = []
        for fut, item in zip(futures, items, strict=True):
            results.append(fut.result())
            bar.update(1, str(item[0]))
    except BaseException:
        # a failed item (or Ctrl-C) stops the run now, not after every other item
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown()
    return results


def _simulate_into(
    folder: Path,
    reps: int,
    seed: int,
    quiet: bool,
    render: str | None,
    jobs: int,
    world: int | None = None,
) -> None:
    """Simulate a labelled dataset into ``folder`` (empty).

    ``render``: None writes the simulator's sensor-model features; ``'recordings'``
    also writes an RGB-D recording per sequence under ``recordings/``; ``'track'``
    replaces the features by those the tracker recovers from rendered frames.
    ``world``: a world of :mod:`tracking.worlds` (its dataset.yaml records it); None
    is the original world without the record.
    """
    from tracking.io import write_dataset
    from tracking.scene import TASKS
    from tracking.world import simulate_dataset, simulate_trajectories
    from tracking.worlds import draw_world, simulate_world_dataset

    if world is not None and world != 0 and render is not None:
        raise BadInput("--render draws the original world's scene only: drop --world or --render")
    drawn = None if world is None else draw_world(world)
    if render != "track":
        with _bar(len(TASKS), "simulate", quiet) as bar:
            for task in TASKS:
                # one task at a time for the progress bar: sequence (task, r) depends only
                # on the seed, the task and r, so the dataset is the same as in one call
                if drawn is None:
                    simulate_dataset(folder, reps=reps, seed=seed, tasks=[task], overwrite=True)
                else:
                    simulate_world_dataset(folder, drawn, reps, seed, [task], overwrite=True)
                bar.update(1, task)
    if render is None:
        return
    trajs = simulate_trajectories(reps, seed)
    items = [(n, t, seed * 1000 + k) for k, (n, t) in enumerate(trajs.items())]
    frames = sum(len(t) for t in trajs.values())
    if render == "recordings":
        rec_dir = folder / "recordings"
        rec_dir.mkdir()
        log.info(
            "rendering %d RGB-D recordings (%d frames) on %d process(es)", len(items), frames, jobs
        )
        with _bar(len(items), "render", quiet) as bar:
            _in_workers(
                write_named_recording, [(str(rec_dir), n, t, s) for n, t, s in items], jobs, bar
            )
        return
    log.info(
        "rendering and tracking %d sequences (%d frames) on %d process(es)",
        len(items),
        frames,
        jobs,
    )
    with _bar(len(items), "render+track", quiet) as bar:
        table = rig_calibration(trajs.values())
        work = [(n, t, s, table, "fast") for n, t, s in items]
        tables = dict(_in_workers(render_and_track, work, jobs, bar))
    write_dataset(
        folder,
        tables,
        fps=next(iter(trajs.values())).fps,
        metadata={
            "description": f"synthetic RGB-D frames (seed {seed}, {reps} repetitions per task) "
            "tracked by tracking.rgbd",
            "seed": int(seed),
        },
        overwrite=True,
    )


#: frames per sequence sampled from a spec unless --length says otherwise
SAMPLE_LENGTH = 200


def _sampling_model(value: str):
    """``--spec``: a spec (file or built-in name) or a trained model file (``.npz``)."""
    from ..hhmm.model import HHMM, from_spec
    from .common import resolve_spec

    path = resolve_spec(value)
    if path.suffix.lower() == ".npz":
        return HHMM.load(path), path
    return from_spec(path), path


def _sample_into(folder: Path, model, spec_path: Path, args) -> None:
    """Sample ``args.reps`` sequences per top-level task of ``model`` into ``folder``."""
    from tracking.io import DEFAULT_FPS, write_dataset

    tasks = len(_names_of(model, args.reps)) // args.reps
    with _bar(tasks * args.reps, "sample", args.quiet) as bar:
        done = [0]

        def progress(kept: int) -> None:
            bar.update(kept - done[0])
            done[0] = kept

        seqs = model.sample_dataset(
            args.reps, args.length, seed=args.seed, missing=args.missing, progress=progress
        )
    write_dataset(
        folder,
        {s.name: s.columns for s in seqs},
        fps=DEFAULT_FPS,
        metadata={
            "description": f"sampled from {spec_path.name} (seed {args.seed}, {args.reps} "
            f"sequences per top-level state, {args.length} frames, "
            f"{args.missing:g} of the observation cells missing)",
            "seed": int(args.seed),
            "spec": str(spec_path),
        },
        overwrite=True,
    )


def _names_of(model, reps: int) -> list[str]:
    from ..hhmm.sampling import dataset_names

    return dataset_names(model, reps)


def _refuse_clash(out: Path, clash: list[str]) -> None:
    if clash:
        raise FileExistsError(
            f"{out}: would replace {', '.join(clash[:5])}{' ...' if len(clash) > 5 else ''}; "
            "nothing written (--force replaces them)"
        )


def _cmd_simulate(args) -> int:
    out = Path(args.out)
    world = getattr(args, "world", None)
    if args.reps is None:  # the original world's 4, 8 in any other (train 1-4, test 5-8)
        args.reps = 4 if not world else 8
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(20, "exists and is not a folder", str(out))
    spec = getattr(args, "spec", None)
    if spec is not None:
        if args.render:
            raise BadInput("--render renders the paper's synthetic world; not with --spec")
        if world is not None:
            raise BadInput("--world draws a world of the paper's synthetic world; not with --spec")
        model, spec_path = _sampling_model(spec)
        args.length = args.length or SAMPLE_LENGTH
        refuse_inputs(out, [spec_path], inside=False)
        from ..hhmm.sampling import check_sampleable

        check_sampleable(model, str(spec_path))  # before anything is written
        names = [f"{n}.csv" for n in _names_of(model, args.reps)]

        def fill(stage: Path) -> None:
            _sample_into(stage, model, spec_path, args)
    else:
        for option, default in (("length", None), ("missing", 0.0)):
            if getattr(args, option, default) != default:
                raise BadInput(f"--{option} applies to --spec (the synthetic world has its own)")
        # the simulator names sequence r of a task <task>_<r>
        from tracking.scene import TASKS

        names = [f"{t.lower()}_{r:02d}.csv" for t in TASKS for r in range(1, args.reps + 1)]

        def fill(stage: Path) -> None:
            _simulate_into(
                stage,
                args.reps,
                args.seed,
                args.quiet,
                "recordings" if args.render else None,
                args.jobs,
                world,
            )

    if out.is_dir() and not args.force:
        # fail before simulating
        _refuse_clash(out, [n for n in names + ["dataset.yaml"] if (out / n).exists()])
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        give_user_mode(stage)  # mkdtemp makes it owner-only, and it becomes --out
        fill(stage)
        made = sorted(p.name for p in stage.iterdir())
        if not out.exists():
            os.replace(stage, out)
        else:
            if not args.force:
                _refuse_clash(out, [n for n in made if (out / n).exists()])
            for n in made:
                if (out / n).is_dir():
                    shutil.rmtree(out / n)
                os.replace(stage / n, out / n)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    n = len([m for m in made if m.endswith(".csv")])
    print(
        f"wrote {n} sequences to {out}"
        + (f" and {n} recordings to {out / 'recordings'}" if args.render else "")
    )
    return EXIT_OK

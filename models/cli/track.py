"""``hhmm track``: an RGB-D recording -> DATA_FORMAT feature columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import EXIT_OK, BadInput, _bar


def _cmd_track(args) -> int:
    out = Path(args.out)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise BadInput(f"{out}: --out must end in .csv or .npz")
    if out.exists() and not args.force:
        raise FileExistsError(f"{out}: exists; not replacing it (--force replaces it)")
    if out.is_dir():
        raise IsADirectoryError(21, "is a folder", str(out))
    from tracking.rgbd import read_recording, track_recording, write_features_csv

    rec = read_recording(args.frames)  # validates the whole folder before the slow part
    with _bar(len(rec), "track", args.quiet) as bar:
        cols = track_recording(
            args.frames,
            progress=lambda done, total: bar.update(1),
            hand_budget=args.hand_budget,
            track_hand=not args.no_hand,
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    write_features_csv(cols, out, overwrite=args.force)
    lost_hand = float(np.isnan(cols["hand_x"]).mean())
    lost_obj = float(np.isnan(cols["object_x"]).mean())
    print(
        f"tracked {len(rec)} frames of {args.frames} -> {out} "
        f"(hand lost in {100 * lost_hand:.0f}% of frames, object in {100 * lost_obj:.0f}%)"
    )
    return EXIT_OK

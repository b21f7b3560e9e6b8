"""Small hand-made trajectories for the tracking tests and benchmarks (independent of
the simulator in tracking/world.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracking._geom import matrix_to_quat, quat_to_matrix, rot_x, rot_z
from tracking.hand_model import finger_slice, rest_pose
from tracking.scene import OBJECTS, Trajectory


def minimum_jerk(T: int, start: int, stop: int) -> np.ndarray:
    """0 before ``start``, 1 after ``stop``, a minimum-jerk ramp between; shape (T,)."""
    s = np.clip((np.arange(T) - start) / max(stop - start, 1), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def object_lift_tilt(object_class: str = "MUG", T: int = 60, xy=(0.40, 0.22)) -> Trajectory:
    """The object stands, is lifted 12 cm, tilted 60 degrees about x and back, while
    a hand hovers beside it (to its +x side, not between it and the camera)."""
    rest = OBJECTS[object_class].rest_height
    lift = minimum_jerk(T, T // 6, T // 2) * 0.12
    tilt = (minimum_jerk(T, T // 2, 3 * T // 4) - minimum_jerk(T, 3 * T // 4, T - 1)) * np.radians(
        60
    )
    # the mug's handle starts towards the camera (which looks from -y) and turns 40 degrees
    spin = np.radians(-120) + minimum_jerk(T, 0, T - 1) * np.radians(40)
    R = rot_z(spin) @ rot_x(tilt)
    pose = np.zeros((T, 7))
    pose[:, 0], pose[:, 1], pose[:, 2] = xy[0], xy[1], rest + lift
    pose[:, 3:] = matrix_to_quat(R)
    hand = np.tile(rest_pose(), (T, 1))
    hand[:, 0] = xy[0] + 0.16 - 0.04 * minimum_jerk(T, 0, T // 3)
    hand[:, 1] = xy[1] - 0.05
    hand[:, 2] = 0.10 + lift
    hand[:, 3:7] = matrix_to_quat(rot_z(np.radians(150)))
    return Trajectory(hand, pose, object_class, "POUR", ["LIFT"] * T, meta={"scene": "lift_tilt"})


def hand_motion(T: int = 24, object_class: str = "BOTTLE") -> Trajectory:
    """A hand turning and translating over the table while it closes and spreads its
    fingers; the object stands behind it and is partly occluded."""
    s = minimum_jerk(T, 0, T - 1)
    wave = np.sin(np.linspace(0, np.pi, T))
    hand = np.tile(rest_pose(), (T, 1))
    hand[:, 0] = 0.40 + 0.10 * s
    hand[:, 1] = 0.08 + 0.03 * wave
    hand[:, 2] = 0.14 - 0.03 * s
    R = rot_z(np.radians(20 + 40 * s)) @ rot_x(np.radians(-25 * wave))
    hand[:, 3:7] = matrix_to_quat(R)
    for k, finger in enumerate(("index", "middle", "ring", "pinky")):
        cols = finger_slice(finger)
        flex = 0.15 + 0.9 * minimum_jerk(T, 2 + k, T - 4)
        hand[:, cols.start] = flex
        hand[:, cols.start + 1] = (0.25 - 0.15 * k) * wave
        hand[:, cols.start + 2] = 0.2 + 0.8 * flex
        hand[:, cols.start + 3] = 0.1 + 0.5 * flex
    thumb = finger_slice("thumb")
    hand[:, thumb.start] = 0.2 + 0.4 * s
    pose = np.zeros((T, 7))
    pose[:] = (0.46, 0.0, OBJECTS[object_class].rest_height, 1, 0, 0, 0)
    return Trajectory(hand, pose, object_class, "SHIFT", ["APPRH"] * T, meta={"scene": "hand"})


def pose_errors(estimate: np.ndarray, truth: np.ndarray, model=None):
    """Per-frame position (m) and orientation (degrees) errors of (T, 7) poses.

    With a :class:`tracking.objects.SurfaceModel`, orientations equal under its
    symmetries count as equal, and for a rotationally symmetric object only the
    z axes are compared."""
    pos = np.linalg.norm(estimate[:, :3] - truth[:, :3], axis=1)
    Re, Rt = quat_to_matrix(estimate[:, 3:]), quat_to_matrix(truth[:, 3:])
    syms = np.eye(3)[None] if model is None else model.symmetries
    cands = Re[:, None] @ syms[None]  # (T, K, 3, 3)
    if model is not None and model.symmetric:
        c = np.einsum("tki,ti->tk", cands[..., :, 2], Rt[:, :, 2])
    else:
        c = (np.trace(np.swapaxes(cands, -1, -2) @ Rt[:, None], axis1=-2, axis2=-1) - 1) / 2
    return pos, np.degrees(np.arccos(np.clip(c.max(axis=1), -1, 1)))


def held_turn_and_shake(T: int = 20, object_class: str = "SALT_SHAKER") -> Trajectory:
    """A hand holding the object from the side turns it over about the forearm
    (12 degrees a frame, as INVRT does at its peak) and then shakes it up and down by
    +-2 cm from one frame to the next (SHAKE at 5 Hz): motions faster than a hand
    tracker's own motion model follows, while the object moves rigidly with the palm."""
    turn = T // 2
    angle = np.radians(12.0) * np.minimum(np.arange(T), turn)
    R0 = rot_z(np.radians(160)) @ rot_x(np.radians(90))  # palm vertical, thumb up
    hand = np.tile(rest_pose(), (T, 1))
    hand[:, :3] = (0.42, 0.10, 0.16)
    shake = np.where(np.arange(T) > turn, 0.02 * (-1.0) ** np.arange(T), 0.0)
    hand[:, 2] += shake
    R = R0[None] @ np.stack([rot_x(a) for a in angle])  # about the palm's own x
    hand[:, 3:7] = matrix_to_quat(R)
    for finger in ("index", "middle", "ring", "pinky"):
        cols = finger_slice(finger)
        hand[:, cols.start : cols.stop] = (0.9, 0.0, 0.9, 0.5)
    # the object sits in the palm (which faces its -z), fingers wrapped round it
    grip = np.array([0.02, 0.0, -0.045])
    pose = np.zeros((T, 7))
    pose[:, :3] = hand[:, :3] + np.einsum("tij,j->ti", R, grip)
    pose[:, 3:] = matrix_to_quat(R @ rot_x(np.radians(-90)))
    return Trajectory(hand, pose, object_class, "SPRINKLE", ["SHAKE"] * T, meta={"scene": "held"})


# ------------------------------------------------------------------ meshes and PLY


def _part_mesh(kind: str, size: tuple, n: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """A closed triangle mesh of one primitive part, in its own frame, wound so that
    the right-hand normals point outwards (as a modelling tool writes them)."""
    if kind == "cylinder":
        r, h = size
        th = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ring = np.stack([r * np.cos(th), r * np.sin(th)], 1)
        v = np.vstack([np.c_[ring, np.full(n, -h / 2)], np.c_[ring, np.full(n, h / 2)]])
        v = np.vstack([v, [0, 0, -h / 2], [0, 0, h / 2]])
        i, j = np.arange(n), (np.arange(n) + 1) % n
        f = np.vstack(
            [
                np.c_[i, j, n + j],
                np.c_[i, n + j, n + i],
                np.c_[np.full(n, 2 * n + 1), n + i, n + j],
                np.c_[np.full(n, 2 * n), j, i],
            ]
        )
        return v, f
    if kind == "box":
        half = np.asarray(size) / 2
        v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
        return v, f
    big, small = size  # torus in the xz plane, axis y
    u, w = np.meshgrid(
        np.linspace(0, 2 * np.pi, n, endpoint=False),
        np.linspace(0, 2 * np.pi, n // 2, endpoint=False),
    )
    u, w = u.ravel(), w.ravel()
    ring = np.stack([np.cos(u), np.zeros_like(u), np.sin(u)], 1)
    v = big * ring + small * (np.cos(w)[:, None] * ring + np.sin(w)[:, None] * np.array([0, 1, 0]))
    iu, iw = np.meshgrid(np.arange(n), np.arange(n // 2))
    k = lambda a, b: (b % (n // 2)) * n + (a % n)  # noqa: E731
    a, b = iu.ravel(), iw.ravel()
    f = np.vstack(
        [np.c_[k(a, b), k(a, b + 1), k(a + 1, b + 1)], np.c_[k(a, b), k(a + 1, b + 1), k(a + 1, b)]]
    )
    # wind outwards: away from the tube's centre line
    centre = big * ring[f[:, 0]]
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, v[f].mean(1) - centre) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def object_mesh(object_class: str) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh of a built-in object's parts (tracking.scene.OBJECTS), in its
    object frame, metres: vertices (V, 3) and faces (F, 3)."""
    verts, faces, offset = [], [], 0
    for part in OBJECTS[object_class].parts:
        v, f = _part_mesh(part.kind, part.size)
        R = quat_to_matrix(np.asarray(part.rotation))
        verts.append(v @ R.T + np.asarray(part.center))
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(verts), np.vstack(faces)


def write_ply(path, vertices, faces, fmt: str = "ascii", extra: bool = False) -> None:
    """Write a PLY file as modelling tools do (independent of tracking/mesh.py):
    ``fmt`` ascii, binary_little_endian or binary_big_endian; ``extra`` adds vertex
    normals and colours and an edge element, which a reader must skip."""
    n_v, n_f = len(vertices), len(faces)
    head = ["ply", f"format {fmt} 1.0", "comment written by tests/tracking_scenes.py"]
    head += [f"element vertex {n_v}", "property float x", "property float y", "property float z"]
    if extra:
        head += ["property float nx", "property float ny", "property float nz"]
        head += ["property uchar red", "property uchar green", "property uchar blue"]
    head += [f"element face {n_f}", "property list uchar int vertex_indices"]
    if extra:
        head += ["element edge 1", "property int vertex1", "property int vertex2"]
    head.append("end_header")
    text = "\n".join(head) + "\n"
    if fmt == "ascii":
        rows = []
        for p in vertices:
            row = " ".join(f"{x:.9g}" for x in p)
            rows.append(row + (" 0 0 1 200 10 10" if extra else ""))
        rows += [f"{len(f)} " + " ".join(str(int(i)) for i in f) for f in faces]
        if extra:
            rows.append("0 1")
        Path(path).write_text(text + "\n".join(rows) + "\n")
        return
    o = "<" if fmt == "binary_little_endian" else ">"
    vfields = [("x", o + "f4"), ("y", o + "f4"), ("z", o + "f4")]
    if extra:
        vfields += [(c, o + "f4") for c in ("nx", "ny", "nz")] + [
            (c, "u1") for c in ("r", "g", "b")
        ]
    vrec = np.zeros(n_v, vfields)
    vrec["x"], vrec["y"], vrec["z"] = vertices.T
    frec = np.zeros(n_f, [("n", "u1"), ("i", o + "i4", (faces.shape[1],))])
    frec["n"], frec["i"] = faces.shape[1], faces
    body = vrec.tobytes() + frec.tobytes()
    if extra:
        body += np.array([0, 1], o + "i4").tobytes()
    Path(path).write_bytes(text.encode() + body)

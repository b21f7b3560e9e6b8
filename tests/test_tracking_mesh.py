"""PLY meshes (tracking/mesh.py) and surface models sampled from them
(tracking.objects.mesh_model): ``object.ply`` of DATA_FORMAT.md, used when given.

The PLY files are written by tests/tracking_scenes.py (its own writer, not the
reader's code), of meshes of the built-in objects' primitives.
"""

import shutil
import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tests.tracking_scenes import object_lift_tilt, object_mesh, pose_errors, write_ply
from tracking.errors import MeshError
from tracking.mesh import read_ply
from tracking.objects import mesh_model, surface_model
from tracking.render import write_recording
from tracking.rgbd import RecordingError, read_recording, track_recording

FORMATS = ["ascii", "binary_little_endian", "binary_big_endian"]


@pytest.fixture(scope="module")
def mug():
    return object_mesh("MUG")


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("extra", [False, True])
def test_reads_every_format(tmp_path, mug, fmt, extra):
    """Vertices and faces as written; other properties and elements skipped."""
    v, f = mug
    write_ply(tmp_path / "m.ply", v, f, fmt, extra)
    mesh = read_ply(tmp_path / "m.ply")
    assert np.allclose(mesh.vertices, v, atol=1e-7) and np.array_equal(mesh.faces, f)


@pytest.mark.parametrize("fmt", FORMATS)
def test_polygons_become_triangle_fans(tmp_path, fmt):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) * 0.1
    write_ply(tmp_path / "q.ply", v, np.array([[0, 1, 2, 3]]), fmt)
    mesh = read_ply(tmp_path / "q.ply")
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert np.isclose(mesh.areas().sum(), 0.01)


def _ascii(tmp_path, body: str, header_extra: str = "", faces: int = 1, verts: int = 3):
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {verts}\nproperty float x\nproperty float y\n"
        f"property float z\n{header_extra}element face {faces}\n"
        "property list uchar int vertex_indices\nend_header\n"
    )
    path = tmp_path / "bad.ply"
    path.write_text(head + body)
    return path


@pytest.mark.parametrize(
    "body,faces,verts,message",
    [
        ("0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", 1, 3, r"vertex index 7 outside 0\.\.2"),
        ("0 0 0\n1 0 0\n", 1, 3, "element 'vertex': 3 rows declared, the file ends after 2"),
        ("0 0 0\n1 0 0\n0 1 0\n3 0 1\n", 1, 3, "element 'face': a row that does not match"),
        ("0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n", 1, 3, "non-finite coordinates"),
        ("0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n", 1, 3, "no triangle of non-zero area"),
        ("0 0 0\n1 0 0\n0 1 0\n2 0 1\n", 1, 3, "element 'face'"),
        ("", 1, 10**12, r"element 'vertex': 1000000000000 rows declared in a \d+-byte file"),
    ],
)
def test_malformed_ascii_names_file_and_element(tmp_path, body, faces, verts, message):
    path = _ascii(tmp_path, body, faces=faces, verts=verts)
    with pytest.raises(MeshError, match=rf"bad\.ply: .*{message}"):
        read_ply(path)


def test_malformed_files(tmp_path, mug):
    v, f = mug
    cases = {
        "text.ply": b"solid cube\nfacet normal 0 0 1\n",  # an STL
        "format.ply": b"ply\nformat binary_middle_endian 1.0\nend_header\n",
        "type.ply": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty real x\nend_header\n",
        "nofaces.ply": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
        b"property float y\nproperty float z\nend_header\n0 0 0\n",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    write_ply(tmp_path / "cut.ply", v, f, "binary_little_endian")
    data = (tmp_path / "cut.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) - 100])
    expected = {
        "text.ply": "not a PLY file",
        "format.ply": "header line 2",
        "type.ply": "header line 4",
        "nofaces.ply": "no 'face' element",
        "cut.ply": "element 'face': .* the file ends before them",
    }
    for name, message in expected.items():
        with pytest.raises(MeshError, match=rf"{name}: .*{message}"):
            read_ply(tmp_path / name)


@pytest.mark.parametrize("object_class", ["MUG", "BOTTLE", "SALT_SHAKER", "BOX", "HAMMER"])
def test_mesh_model_matches_the_built_in_model(object_class):
    """Samples of the mesh lie on the built-in surface (within the meshes' chord
    error), normals agree, and symmetry, symmetries and resting height are found."""
    v, f = object_mesh(object_class)
    m, ref = mesh_model(v, f, object_class), surface_model(object_class)
    d, i = cKDTree(ref.points).query(m.points)
    assert np.median(d) < 0.003
    near = d < 0.002
    assert np.median(np.einsum("ij,ij->i", m.normals[near], ref.normals[i[near]])) > 0.95
    assert m.symmetric == ref.symmetric and len(m.symmetries) == len(ref.symmetries)
    assert np.isclose(m.rest_height, ref.rest_height, atol=1e-6)


def test_inside_out_mesh_gets_outward_normals():
    v, f = object_mesh("BOX")
    m = mesh_model(v, f[:, ::-1], "BOX")
    assert np.all(np.einsum("ij,ij->i", m.normals, m.points) > 0)


# ------------------------------------------------------------- object.ply in a recording


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    traj = object_lift_tilt("MUG", 12)
    return traj, write_recording(tmp_path_factory.mktemp("rec") / "take", traj, seed=5)


def test_object_ply_is_used_and_tracks_as_the_built_in_model(take, tmp_path):
    traj, folder = take
    with_mesh = tmp_path / "with_mesh"
    shutil.copytree(folder, with_mesh)
    v, f = object_mesh("MUG")
    write_ply(with_mesh / "object.ply", v, f, "binary_little_endian")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "meshes are not supported" any more
        rec = read_recording(with_mesh)
    assert rec.mesh is not None and len(rec.mesh.faces) == len(f)
    errors = {}
    for name, path in (("built-in", folder), ("mesh", with_mesh)):
        cols = track_recording(path, track_hand=False)
        obj = np.stack([cols[c] for c in ("object_x", "object_y", "object_z")], 1)
        quat = np.stack([cols[c] for c in ("object_qw", "object_qx", "object_qy", "object_qz")], 1)
        pos, ang = pose_errors(np.c_[obj, quat], traj.object_pose, surface_model("MUG"))
        errors[name] = (np.median(pos), np.median(ang))
    assert errors["mesh"][0] <= 0.005 and errors["mesh"][1] <= 5.0
    assert errors["mesh"][0] <= errors["built-in"][0] + 0.002
    assert errors["mesh"][1] <= errors["built-in"][1] + 2.0


def test_object_ply_in_millimetres_warns_and_is_scaled(take, tmp_path):
    folder = tmp_path / "mm"
    shutil.copytree(take[1], folder)
    v, f = object_mesh("MUG")
    write_ply(folder / "object.ply", v * 1000, f)
    with pytest.warns(UserWarning, match=r"object\.ply: .*read as millimetres"):
        rec = read_recording(folder)
    assert np.allclose(rec.mesh.vertices, v, atol=1e-6)


def test_malformed_object_ply_is_a_recording_error(take, tmp_path):
    folder = tmp_path / "bad"
    shutil.copytree(take[1], folder)
    (folder / "object.ply").write_text("ply\nformat ascii 1.0\nend_header\n")
    with pytest.raises(RecordingError, match=r"object\.ply: no 'vertex' element"):
        read_recording(folder)

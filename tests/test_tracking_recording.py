"""Recording folders (tracking/recording.py): ``recording.yaml`` and the frame lists
validated with the file and field named; implausible intrinsics warned about.

The cases come from issue 10's adversarial findings on RGB-D folders. The tests import
through :mod:`tracking.rgbd`, the tracker's public entry point.
"""

import shutil
import warnings

import cv2
import numpy as np
import pytest
import yaml

from tests.tracking_scenes import object_lift_tilt
from tracking.calibration import CalibrationError
from tracking.camera import CameraPose
from tracking.render import default_camera, write_recording
from tracking.rgbd import RecordingError, read_recording, track_recording


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 4-frame recording at 320 x 240."""
    return write_recording(tmp_path_factory.mktemp("rec") / "take", object_lift_tilt("MUG", 4))


@pytest.fixture
def folder(small, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(small, dst)
    return dst


def _edit(folder, change):
    path = folder / "recording.yaml"
    meta = yaml.safe_load(path.read_text())
    change(meta)
    path.write_text(yaml.safe_dump(meta))


def _set(section, key, value):
    def change(meta):
        (meta[section] if section else meta)[key] = value

    return change


# ------------------------------------------------------------------ frame lists


def test_huge_frame_number_reports_the_first_missing_frame(folder):
    """``color/999999999.png`` made the reader build a set of a billion numbers."""
    shutil.copy(folder / "color" / "000000.png", folder / "color" / "999999999.png")
    with pytest.raises(RecordingError, match=r"color/000004\.png: frame 4 is missing") as e:
        read_recording(folder)
    assert "999999999.png" in str(e.value) and e.value.path.endswith("000004.png")


@pytest.mark.parametrize("other", ["3.png", "000003.jpg", "03.PNG"])
def test_two_files_for_one_frame_are_an_error_naming_both(folder, other):
    shutil.copy(folder / "color" / "000003.png", folder / "color" / other)
    with pytest.raises(RecordingError, match="frame 3 has two files") as e:
        read_recording(folder)
    assert "000003.png" in str(e.value) and other in str(e.value)


# ------------------------------------------------------------------ recording.yaml


@pytest.mark.parametrize(
    "section,key,value",
    [
        ("camera", "fx", 1.0e300),
        ("camera", "fy", 1.0e300),
        ("camera", "cx", 1.0e300),
        ("chessboard", "square", 1.0e300),
        ("chessboard", "square", 25),  # millimetres
        ("chessboard", "square", 0.0),
        (None, "depth_scale", 1.0e300),
        (None, "fps", 1.0e-300),
        ("camera", "width", 320.7),
        ("camera", "height", 240.5),
        ("camera", "width", True),
        ("camera", "width", 0),
    ],
)
def test_out_of_range_fields_are_refused_naming_file_and_field(folder, section, key, value):
    _edit(folder, _set(section, key, value))
    field = f"{section}.{key}" if section else key
    with pytest.raises(RecordingError, match=rf"recording\.yaml: '{field}'") as e:
        read_recording(folder)
    assert e.value.field == field and e.value.path.endswith("recording.yaml")


def test_yaml_1_2_exponents_are_numbers(folder):
    """PyYAML reads ``fx: 1.0e300`` (no sign in the exponent) as a string: it is still
    checked as the number it means."""
    path = folder / "recording.yaml"
    text = path.read_text()
    path.write_text(text.replace("fx: 262.5", "fx: 1.0e300"))
    with pytest.raises(RecordingError, match=r"'camera\.fx': expected a number in \[.*1e\+300"):
        read_recording(folder)
    path.write_text(text.replace("fx: 262.5", "fx: 2.625e2"))
    assert read_recording(folder).intr.fx == 262.5


def test_whole_float_sizes_are_accepted(folder):
    _edit(folder, _set("camera", "width", 320.0))
    assert read_recording(folder).intr.width == 320


def test_non_utf8_recording_yaml(folder):
    path = folder / "recording.yaml"
    path.write_bytes(path.read_bytes().replace(b"MUG", b"MUG\xff\xfe"))
    with pytest.raises(RecordingError, match=r"recording\.yaml: not UTF-8 text \(byte 0xff"):
        read_recording(folder)


def test_oversized_recording_yaml(folder):
    (folder / "recording.yaml").write_bytes(b"#" * (2 << 20))
    with pytest.raises(RecordingError, match="bytes; expected a small YAML file"):
        read_recording(folder)


def test_unknown_setting_warns(folder):
    _edit(folder, _set(None, "table_to_kamera", [[1, 0, 0, 0]]))
    with pytest.warns(UserWarning, match="table_to_kamera"):
        read_recording(folder)


@pytest.mark.parametrize("factor", [10.0, 0.1])
def test_focal_length_off_by_ten_warns_naming_the_field(folder, factor):
    meta = yaml.safe_load((folder / "recording.yaml").read_text())
    _edit(folder, _set("camera", "fx", meta["camera"]["fx"] * factor))
    with pytest.warns(UserWarning, match=r"'camera\.fx' = .* field of view"):
        read_recording(folder)


def test_focal_lengths_that_differ_warn(folder):
    meta = yaml.safe_load((folder / "recording.yaml").read_text())
    _edit(folder, _set("camera", "fx", meta["camera"]["fx"] * 1.5))
    with pytest.warns(UserWarning, match=r"'camera\.fx' = .* and 'camera\.fy' = .* differ"):
        read_recording(folder)


def test_intrinsics_off_warn_when_every_frame_is_lost(folder):
    """fx and fy 2.5x too large give a plausible field of view (no warning when read) but
    put the board 2.5x further away than the depth says: the tracker says so, naming the
    fields, and that the object was lost in every frame."""
    meta = yaml.safe_load((folder / "recording.yaml").read_text())

    def change(m):
        m["camera"]["fx"] = meta["camera"]["fx"] * 2.5
        m["camera"]["fy"] = meta["camera"]["fy"] * 2.5

    _edit(folder, change)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_recording(folder)
    with pytest.warns(UserWarning) as record:
        f = track_recording(folder, track_hand=False)
    text = " | ".join(str(w.message) for w in record)
    assert "by its depth pixels" in text and "'camera.fx'" in text
    assert np.isnan(f["object_x"]).all() and "lost in every frame" in text


def test_a_read_recording_is_tracked_without_reading_it_again(folder):
    meta = yaml.safe_load((folder / "recording.yaml").read_text())
    _edit(folder, _set("camera", "cx", meta["camera"]["cx"] + 200))  # warns when read
    with pytest.warns(UserWarning, match="outside the image"):
        rec = read_recording(folder)
    (folder / "recording.yaml").unlink()  # not read again
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        track_recording(rec, track_hand=False)
    assert not [w for w in record if "outside the image" in str(w.message)]


def test_good_recording_reads_without_warnings(folder):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = read_recording(folder)
    assert len(rec) == 4 and rec.table_to_camera is None


# ------------------------------------------------------- table_to_camera (no board)


def _matrix(pose: CameraPose) -> list:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = pose.R, pose.t
    return M.round(6).tolist()


def _hide_board(folder):
    for p in (folder / "color").glob("*.png"):
        cv2.imwrite(str(p), cv2.GaussianBlur(cv2.imread(str(p)), (0, 0), 6))


def test_given_extrinsics_replace_the_board(folder):
    """DATA_FORMAT.md: ``table_to_camera`` (4 x 4, metres) when there is no board."""
    _hide_board(folder)
    with pytest.raises(CalibrationError, match="table_to_camera"):
        track_recording(folder, track_hand=False)
    _edit(folder, _set(None, "table_to_camera", _matrix(default_camera())))
    rec = read_recording(folder)
    assert np.allclose(rec.table_to_camera.R, default_camera().R, atol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = track_recording(folder, track_hand=False)
    truth = object_lift_tilt("MUG", 4).object_pose
    pos = np.stack([f["object_x"], f["object_y"], f["object_z"]], 1)
    assert np.median(np.linalg.norm(pos - truth[:, :3], axis=1)) <= 0.005


def test_given_extrinsics_that_put_the_table_too_high_warn(folder):
    pose = default_camera()
    lowered = CameraPose(pose.R, pose.t + pose.R @ np.array([0.0, 0.0, 0.3]))  # camera 30 cm lower
    _edit(folder, _set(None, "table_to_camera", _matrix(lowered)))
    with pytest.warns(
        UserWarning,
        match=r"'table_to_camera' puts the table where only \d+% of .*depth pixels are \(within 2 cm\);",
    ):
        track_recording(folder, track_hand=False)


def test_inverted_extrinsics_warn_with_a_hint(folder):
    pose = default_camera()
    _edit(folder, _set(None, "table_to_camera", _matrix(CameraPose(pose.R.T, -pose.R.T @ pose.t))))
    with pytest.warns(UserWarning, match="its inverse fits: camera_to_table given"):
        track_recording(folder, track_hand=False)


@pytest.mark.parametrize(
    "value,message",
    [
        ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], "4 x 4 matrix"),
        ([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]], "rotation"),
        ("identity", "4 x 4 matrix"),
        ([["a"] * 4] * 4, "4 x 4 matrix"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 800], [0, 0, 0, 1]], "over 100 m"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]], "camera below the table"),
    ],
)
def test_malformed_extrinsics_are_refused(folder, value, message):
    _edit(folder, _set(None, "table_to_camera", value))
    with pytest.raises(RecordingError, match=rf"recording\.yaml: 'table_to_camera'.*{message}"):
        read_recording(folder)


# ------------------------------------------------------------- small board, end to end


def test_small_board_recording_is_calibrated(tmp_path):
    """320 x 240 with the camera 1 m from the work area, 40 degrees up: the board is
    ~50 px wide, which findChessboardCorners alone did not find."""
    pose = default_camera(target=(0.40, 0.10, 0.12), distance=1.0, elevation_deg=40, azimuth_deg=60)
    traj = object_lift_tilt("MUG", 3)
    folder = write_recording(tmp_path / "take", traj, pose=pose)
    f = track_recording(folder, track_hand=False)
    pos = np.stack([f["object_x"], f["object_y"], f["object_z"]], 1)
    assert np.nanmedian(np.linalg.norm(pos - traj.object_pose[:, :3], axis=1)) <= 0.01

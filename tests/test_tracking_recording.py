"""Recording folders (tracking/recording.py): ``recording.yaml`` and the frame lists
validated with the file and field named; implausible intrinsics warned about.

The cases come from issue 10's adversarial findings on RGB-D folders. The tests import
through :mod:`tracking.rgbd`, the tracker's public entry point.
"""

import shutil
import warnings

import numpy as np
import pytest
import yaml

from tests.tracking_scenes import object_lift_tilt
from tracking.render import write_recording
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


def test_good_recording_reads_without_warnings(folder):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = read_recording(folder)
    assert len(rec) == 4 and rec.table_to_camera is None

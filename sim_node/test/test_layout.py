"""Sensor layouts, their YAML files, and normalize()."""

import math

import numpy as np
import pytest

from navhd.layout import (
    MB1010_MAX_RANGE,
    MB1010_MIN_RANGE,
    SensorLayout,
    SensorSpec,
    default_layout,
    load_layout,
    normalize,
    ring_layout,
    save_layout,
)


def test_default_layout_is_eight_mb1010s_on_corners_and_sides():
    layout = default_layout()
    assert len(layout) == 8
    arr = layout.as_arrays()
    assert np.allclose(arr["min_range"], 0.1524) and np.allclose(arr["max_range"], 6.4516)
    # Four on the sides (one coordinate zero), four on the corners (both at the half extents).
    on_side = (np.abs(arr["x"]) < 1e-12) | (np.abs(arr["y"]) < 1e-12)
    assert on_side.sum() == 4
    # Each faces outwards: the beam axis points away from the robot's centre.
    assert np.all(arr["x"] * np.cos(arr["yaw"]) + arr["y"] * np.sin(arr["yaw"]) > 0)
    assert len(set(layout.frame_ids)) == 8


def test_ring_layout_any_count_up_to_128():
    for n in (1, 7, 108, 128):
        layout = ring_layout(n, fov=2 * math.pi / max(n, 3))
        assert len(layout) == n
    with pytest.raises(ValueError):
        ring_layout(129)
    with pytest.raises(ValueError):
        ring_layout(0)


def test_yaml_round_trip(tmp_path):
    layout = ring_layout(12, fov=0.3)
    save_layout(layout, tmp_path / "l.yaml")
    assert load_layout(tmp_path / "l.yaml") == layout


@pytest.mark.parametrize(
    "text",
    [
        "sensors: [",  # not YAML
        "version: 1",  # no sensors
        "sensors: 3",
        "sensors:\n- {frame_id: a, x: 0, y: 0, yaw: 0, fov: 4.0}",  # fov >= pi
        "sensors:\n- {frame_id: a, x: 0, y: 0, yaw: .nan}",
        "sensors:\n- {frame_id: a, x: 0, y: 0, yaw: 0, colour: red}",
        "sensors:\n- {frame_id: a, x: 0, y: 0, yaw: 0}\n- {frame_id: a, x: 0, y: 0, yaw: 1}",
    ],
)
def test_corrupt_layout_files_raise_value_error(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError):
        load_layout(path)


def test_bad_specs_raise():
    with pytest.raises(ValueError):
        SensorSpec("s", 0, 0, 0, min_range=1.0, max_range=0.5)
    with pytest.raises(ValueError):
        SensorSpec("s", math.inf, 0, 0)
    with pytest.raises(ValueError):
        SensorLayout(())


def test_normalize_follows_rep117():
    layout = default_layout()
    r = np.array([np.inf, -np.inf, np.nan, 0.0, MB1010_MAX_RANGE / 2, 100.0, -1.0,
                  MB1010_MIN_RANGE])  # fmt: skip
    out = normalize(r, layout)
    assert out.dtype == np.float32
    assert out[0] == 1.0 and out[1] == 0.0 and np.isnan(out[2])
    assert out[3] == 0.0 and out[4] == pytest.approx(0.5) and out[5] == 1.0 and out[6] == 0.0
    assert out[7] == pytest.approx(MB1010_MIN_RANGE / MB1010_MAX_RANGE)
    batch = normalize(np.stack([r, r]), layout)
    assert batch.shape == (2, 8)
    np.testing.assert_array_equal(batch[1], out)
    with pytest.raises(ValueError):
        normalize(np.zeros(7), layout)


def test_numpy_numbers_are_accepted_as_plain_floats():
    spec = SensorSpec("s", np.float32(0.1), np.int64(0), np.float64(0.5))
    assert type(spec.x) is float and spec.x == pytest.approx(0.1) and spec.y == 0.0
    with pytest.raises(ValueError):
        SensorSpec("s", "0.1", 0, 0)

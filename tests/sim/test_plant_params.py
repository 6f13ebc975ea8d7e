"""PlantParams loading: defaults, overrides, clear errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sim_board.plant_params import (
    DEFAULT_PARAMS_PATH,
    PlantParams,
    load_param_ranges,
    load_plant_params,
)


def test_defaults_load_and_are_frozen() -> None:
    p = load_plant_params()
    assert isinstance(p, PlantParams)
    assert p.n_segments == 5
    assert p.motor_stall_torque_nm == pytest.approx(0.441)
    assert p.arm_mass_kg == pytest.approx(0.060)
    assert p.tendon_initial_stretch_m == (0.0, 0.0, 0.0, 0.0)
    assert p.stall_tension_n == pytest.approx(0.441 / p.pulley_radius_m)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.payload_kg = 1.0  # type: ignore[misc]


def test_every_default_has_a_comment() -> None:
    lines = DEFAULT_PARAMS_PATH.read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith("range."):  # beside its default, with its own source
            key = line.split("=")[0].strip().removeprefix("range.")
            assert lines[i - 1].startswith(f"{key} = "), f"range of {key} not beside its default"
            continue
        if "=" in line and not line.lstrip().startswith("#"):
            assert lines[i - 1].lstrip().startswith("#"), f"no assumption comment above {line!r}"


def test_uncertain_parameters_have_ranges_with_sources() -> None:
    ranges = load_param_ranges()  # raises if a default is outside its range
    for key in ("joint_stiffness_nm_per_rad", "tendon_stiffness_n_per_m", "friction_coefficient",
                "tendon_breakaway_n", "creep_primary_m_per_n",
                "creep_secondary_strain_rate_per_s", "spool_slip_per_n",
                "spool_layer_growth_m_per_rad", "torque_sensor_gain", "torque_sensor_offset_nm",
                "imu_gyro_noise_rad_s", "imu_ee_gyro_bias_rad_s", "pulley_radius_m",
                "disk_radius_m", "segment_length_m"):
        r = ranges[key]
        assert r.lo < r.hi, key
        assert r.source.strip(), key
    # a source is a named document or the word "assumption", never blank
    assert all("assumption" in r.source or "Specification" in r.source
               for r in ranges.values())


def test_a_default_outside_its_range_is_refused(tmp_path: Path) -> None:
    text = DEFAULT_PARAMS_PATH.read_text().replace(
        "range.joint_stiffness_nm_per_rad = { lo = 0.5,",
        "range.joint_stiffness_nm_per_rad = { lo = 1.5,")
    bad = tmp_path / "p.toml"
    bad.write_text(text)
    with pytest.raises(ValueError, match="joint_stiffness_nm_per_rad"):
        load_param_ranges(bad)
    load_plant_params(bad)  # the parameters themselves still load
    bad.write_text(DEFAULT_PARAMS_PATH.read_text().replace(
        "range.joint_stiffness_nm_per_rad", "range.joint_stiffnes_nm_per_rad"))
    with pytest.raises(ValueError, match="did you mean"):
        load_plant_params(bad)


def test_overrides_and_replace() -> None:
    p = load_plant_params(payload_kg=0.26, tendon_initial_stretch_m=[0.001, 0.002, 0.0, 0])
    assert p.payload_kg == 0.26
    assert p.tendon_initial_stretch_m == (0.001, 0.002, 0.0, 0.0)
    q = p.replace(joint_stiffness_nm_per_rad=2)
    assert q.joint_stiffness_nm_per_rad == 2.0 and isinstance(q.joint_stiffness_nm_per_rad, float)


def test_unknown_override_names_the_key() -> None:
    with pytest.raises(ValueError, match=r"payload_kgs.*did you mean 'payload_kg'"):
        load_plant_params(payload_kgs=0.1)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("n_segments", 5.0),
        ("payload_kg", "heavy"),
        ("tendon_initial_stretch_m", [0.0, 0.0]),
        ("segment_length_m", -0.1),
        ("integrator_theta", 0.3),
        ("payload_kg", 0.9),
    ],
)
def test_bad_values_are_rejected(key: str, value: object) -> None:
    with pytest.raises(ValueError, match=key):
        load_plant_params(**{key: value})


def test_bad_file_keys(tmp_path: Path) -> None:
    text = DEFAULT_PARAMS_PATH.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("joint_gap_m =", "joint_gapp_m ="))
    with pytest.raises(ValueError, match="joint_gapp_m"):
        load_plant_params(bad)
    missing = tmp_path / "missing.toml"
    missing.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("d_base_m")))
    with pytest.raises(ValueError, match=r"missing.*d_base_m"):
        load_plant_params(missing)


def test_docs_list_every_parameter() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "simulator.md").read_text()
    for field in dataclasses.fields(PlantParams):
        assert f"`{field.name}`" in doc, field.name

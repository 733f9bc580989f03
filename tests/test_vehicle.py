"""The vehicle files and their loader: the paper's values, realistic deflections, and every kind of bad file.

References: Mouhinguou & Azouz (IMECE 2008), section 3 and Fig. 1 (mass, arm length, E, hover speed, rotor
numbering), the cantilever formula P L^3 / (3 EI) for static tip deflection, and the loader's own contract
(``load_vehicle``: "raise VehicleError naming the file and field on any problem").

Bad files are modified copies of the shipped ``vehicles/xsf.toml``, read at test time so that sections added later
(e.g. ``[sensors]``) come along; each edit changes, adds or removes a single key (or table) in a tmp_path copy.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from xsf_sitl.dynamics.structure import build_tables
from xsf_sitl.vehicle import GRAVITY_M_S2, Vehicle, VehicleError, default_vehicle_path, load_vehicle

VEHICLES = Path(__file__).resolve().parent.parent / "vehicles"
XSF = VEHICLES / "xsf.toml"
CARBON = VEHICLES / "xsf_carbon.toml"


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


# ----------------------------------------------------------------------------------------------------------------
# Section-aware single-key edits of the TOML text (keys such as length_m occur in several tables)

_HEADER = re.compile(r"^\s*(\[\[?[^\]]+\]\]?)\s*(#.*)?$")


def _span(lines: list[str], header: str, occurrence: int = 0) -> tuple[int, int]:
    """Line range [start, end) of the body of table ``header`` ("" = top level), its ``occurrence``-th instance.

    ``header`` is a table name ("arm" for ``[arm]``) or a bracketed header ("[[rotors]]")."""
    if header and not header.startswith("["):
        header = f"[{header}]"
    starts = [i for i, line in enumerate(lines) if _HEADER.match(line)]
    if header == "":
        return 0, starts[0] if starts else len(lines)
    found = [i for i in starts if _HEADER.match(lines[i]).group(1).replace(" ", "") == header]
    if len(found) <= occurrence:
        raise AssertionError(f"{header} #{occurrence} not in the shipped vehicle file")
    first = found[occurrence] + 1
    later = [i for i in starts if i >= first]
    return first, later[0] if later else len(lines)


def _key_line(lines: list[str], header: str, key: str, occurrence: int = 0) -> int:
    start, end = _span(lines, header, occurrence)
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=")
    for i in range(start, end):
        if pattern.match(lines[i]):
            return i
    raise AssertionError(f"{header}.{key} not in the shipped vehicle file")


def set_key(header: str, key: str, literal: str, occurrence: int = 0) -> Callable[[str], str]:
    """Replace the value of one key by a TOML literal (comments on that line go too)."""

    def edit(text: str) -> str:
        lines = text.splitlines()
        lines[_key_line(lines, header, key, occurrence)] = f"{key} = {literal}"
        return "\n".join(lines) + "\n"

    return edit


def drop_key(header: str, key: str, occurrence: int = 0) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        del lines[_key_line(lines, header, key, occurrence)]
        return "\n".join(lines) + "\n"

    return edit


def rename_key(header: str, key: str, new: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        i = _key_line(lines, header, key)
        lines[i] = re.sub(rf"^(\s*){re.escape(key)}", rf"\g<1>{new}", lines[i])
        return "\n".join(lines) + "\n"

    return edit


def add_key(header: str, line: str) -> Callable[[str], str]:
    """Insert ``line`` as the first entry of table ``header`` (top level: before the first table)."""

    def edit(text: str) -> str:
        lines = text.splitlines()
        start, end = _span(lines, header)
        lines.insert(end if header == "" else start, line)
        return "\n".join(lines) + "\n"

    return edit


def drop_table(header: str, occurrence: int = 0) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        start, end = _span(lines, header, occurrence)
        del lines[start - 1 : end]
        return "\n".join(lines) + "\n"

    return edit


def duplicate_table(header: str, occurrence: int = 0) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        start, end = _span(lines, header, occurrence)
        lines[end:end] = lines[start - 1 : end]
        return "\n".join(lines) + "\n"

    return edit


def write_edited(tmp_path: Path, edit: Callable[[str], str], name: str = "vehicle.toml") -> Path:
    path = tmp_path / name
    path.write_text(edit(XSF.read_text(encoding="utf-8")), encoding="utf-8")
    return path


def test_edit_helpers_leave_an_unedited_copy_loadable(tmp_path):
    # The helpers themselves: a copy with a no-op edit (same value written back) must load and equal the original,
    # so every failure below is due to the one edit, not to the copying.
    original = load_vehicle(XSF)
    path = write_edited(tmp_path, set_key("arm", "length_m", repr(original.arm.length_m)))
    copy = load_vehicle(path)
    assert copy.source == str(path)
    assert replace(copy, source=original.source) == original


# ----------------------------------------------------------------------------------------------------------------
# The shipped vehicles


@pytest.fixture(scope="module", params=[XSF, CARBON], ids=["xsf", "xsf_carbon"])
def shipped(request) -> Vehicle:
    return load_vehicle(request.param)


def test_default_vehicle_path_is_the_shipped_xsf():
    assert default_vehicle_path() == XSF


def test_shipped_vehicles_load_with_the_papers_values(shipped):
    # Paper, section 3: M = 2.2 kg, L = 0.23 m, hover 607.37 rad/s (both builds share geometry and masses).
    # Exact equality: these are literals copied from the paper into the TOML.
    assert shipped.total_mass_kg == 2.2
    assert shipped.arm.length_m == 0.23
    assert shipped.rotor.hover_speed_rad_s == 607.37
    assert shipped.source.endswith(".toml")
    # k_L = M g / (4 w^2) (paper eq. 40, thrust balance at hover): the file's 1.4626e-5 is that value rounded to
    # five significant figures, so 0.1 % covers the rounding (0.03 %) and nothing else.
    k_l = shipped.rotor.lift_coefficient_n_s2
    expected = shipped.total_mass_kg * GRAVITY_M_S2 / (4.0 * shipped.rotor.hover_speed_rad_s**2)
    assert rel(k_l, expected) < 1e-3
    assert rel(k_l, 1.4626e-5) < 1e-3
    # the parts leave a positive mass for the central body
    assert 0.0 < shipped.central_body_mass_kg < shipped.total_mass_kg


def test_youngs_modulus_of_each_build():
    # Paper: E = 1.15e9 Pa for every flexible body; the carbon build uses a real carbon tube, 100x stiffer.
    xsf, carbon = load_vehicle(XSF), load_vehicle(CARBON)
    assert xsf.name == "xsf" and carbon.name == "xsf-carbon"
    assert xsf.arm.youngs_modulus_pa == 1.15e9
    assert xsf.blade.youngs_modulus_pa == 1.15e9
    assert carbon.arm.youngs_modulus_pa == 1.15e11


def test_rotor_numbering_follows_paper_fig1(shipped):
    # Paper Fig. 1 ("+" frame): arm 2 along +x_c (azimuth 0), arm 1 along +y_c (90), arm 3 opposite 1, arm 4
    # opposite 2; rotors 1, 2 clockwise, 3, 4 counter-clockwise; rotors 1 and 3 swivel within +-20 deg.
    by_number = {r.number: r for r in shipped.rotors}
    assert sorted(by_number) == [1, 2, 3, 4]
    expected = {1: (90.0, "cw", True), 2: (0.0, "cw", False), 3: (270.0, "ccw", True), 4: (180.0, "ccw", False)}
    for number, (azimuth, spin, swivels) in expected.items():
        r = by_number[number]
        assert (r.arm_azimuth_deg, r.spin, r.swivels) == (azimuth, spin, swivels), number
        assert r.spin_sign == (1.0 if spin == "cw" else -1.0)
    assert shipped.rotor.swivel_max_deg == 20.0


def test_arm_roots_point_along_the_papers_axes(shipped):
    # The numbering as the model uses it: the root of arm j (rotor j) in body FRD axes.  Arm 2 along +x, arm 1
    # along +y, at the rim radius.  Tolerance: cos/sin of 90 deg leave ~1e-17 m.
    tables, _, _ = build_tables(shipped)
    r = shipped.arm.root_radius_m
    np.testing.assert_allclose(tables.arm_root[0], [0.0, r, 0.0], atol=1e-12)
    np.testing.assert_allclose(tables.arm_root[1], [r, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tables.arm_root[2], [0.0, -r, 0.0], atol=1e-12)
    np.testing.assert_allclose(tables.arm_root[3], [-r, 0.0, 0.0], atol=1e-12)


def _static_tip_deflection_m(v: Vehicle) -> float:
    """Cantilever tip deflection P L^3 / (3 EI) under one rotor's hover thrust minus the weight at the tip."""
    thrust = v.rotor.lift_coefficient_n_s2 * v.rotor.hover_speed_rad_s**2
    load = thrust - v.mass_at_arm_tip_kg * GRAVITY_M_S2
    assert load > 0.0
    return load * v.arm.length_m**3 / (3.0 * v.arm.bending_stiffness_nm2)


def test_paper_vehicle_arm_deflects_millimetres_at_hover():
    # The issue asks for a visibly flexible paper vehicle: 5-30 mm at the tip in hover (about 12 mm with the
    # shipped 16/14 mm tube and E = 1.15e9).  Bounds are the issue's, not a numerical tolerance.
    v = load_vehicle(XSF)
    # EI of the round tube, independently: pi/64 (D^4 - d^4) E
    d_o = v.arm.outer_diameter_m
    d_i = d_o - 2.0 * v.arm.wall_thickness_m
    assert rel(v.arm.bending_stiffness_nm2, math.pi / 64.0 * (d_o**4 - d_i**4) * 1.15e9) < 1e-12
    assert 5e-3 < _static_tip_deflection_m(v) < 30e-3


def test_carbon_vehicle_arm_is_stiff():
    # A real carbon tube barely bends: below 0.5 mm at hover (about 0.12 mm); bound from the issue.
    assert _static_tip_deflection_m(load_vehicle(CARBON)) < 0.5e-3


# ----------------------------------------------------------------------------------------------------------------
# Bad vehicle files: (edit of the shipped xsf.toml, substring the VehicleError message must contain)

BAD_FILES = [
    # missing keys and tables
    pytest.param(drop_key("arm", "length_m"), "arm.length_m is missing", id="missing-arm-length"),
    pytest.param(drop_key("rotor", "hover_speed_rad_s"), "rotor.hover_speed_rad_s is missing", id="missing-hover"),
    pytest.param(drop_key("[[rotors]]", "spin", 2), "rotors[2].spin is missing", id="missing-rotor-spin"),
    pytest.param(drop_key("", "total_mass_kg"), "total_mass_kg is missing", id="missing-total-mass"),
    pytest.param(drop_table("[imu]"), "imu is missing", id="missing-imu-table"),
    # non-finite values (TOML nan / inf literals)
    pytest.param(set_key("arm", "youngs_modulus_pa", "nan"), "arm.youngs_modulus_pa must be finite", id="nan-E"),
    pytest.param(set_key("rotor", "hover_speed_rad_s", "inf"), "rotor.hover_speed_rad_s must be finite",
                 id="inf-hover"),
    pytest.param(set_key("blade", "length_m", "-inf"), "blade.length_m must be finite", id="minus-inf"),
    pytest.param(set_key("imu", "position_m", "[0.02, nan, -0.02]"), "imu.position_m[1] must be a finite",
                 id="nan-in-vector"),
    pytest.param(set_key("arm", "damping_ratio", "[0.02, nan]"), "arm.damping_ratio[1] must be a finite",
                 id="nan-damping"),
    # negative / out-of-range values
    pytest.param(set_key("blade", "chord_m", "-0.02"), "blade.chord_m must be positive", id="negative-chord"),
    pytest.param(set_key("arm", "youngs_modulus_pa", "0.0"), "arm.youngs_modulus_pa must be positive", id="zero-E"),
    pytest.param(set_key("arm", "tip_mass_kg", "-0.07"), "arm.tip_mass_kg must not be negative", id="negative-tip"),
    pytest.param(set_key("landing_gear", "damping_n_s_m", "-1.0"), "landing_gear.damping_n_s_m must not be negative",
                 id="negative-gear-damping"),
    pytest.param(set_key("arm", "damping_ratio", "[0.02, 1.5]"), "arm.damping_ratio[1] must be a damping ratio",
                 id="damping-over-1"),
    pytest.param(set_key("numerics", "quadrature_points", "1"), "numerics.quadrature_points must be at least 2",
                 id="one-quadrature-point"),
    pytest.param(set_key("rotor", "swivel_max_deg", "95.0"), "rotor.swivel_max_deg must not exceed 90",
                 id="swivel-over-90"),
    # wrong types
    pytest.param(set_key("arm", "length_m", '"0.23"'), "arm.length_m must be a number", id="string-for-number"),
    pytest.param(set_key("arm", "length_m", "true"), "arm.length_m must be a number", id="bool-for-number"),
    pytest.param(set_key("arm", "modes", "2.0"), "arm.modes must be an integer", id="float-for-integer"),
    pytest.param(set_key("[[rotors]]", "swivels", "1"), "rotors[0].swivels must be true or false", id="int-for-bool"),
    pytest.param(set_key("[[rotors]]", "spin", '"clockwise"', 1), "rotors[1].spin must be one of cw, ccw",
                 id="bad-spin"),
    pytest.param(set_key("", "name", "42"), "name must be a string", id="number-for-name"),
    pytest.param(set_key("landing_gear", "feet_m", "[[0.09, 0.09], [-0.09, 0.09, 0.15], [0.0, -0.09, 0.15]]"),
                 "landing_gear.feet_m[0] must be a list of 3", id="short-foot"),
    # unknown / mistyped keys
    pytest.param(add_key("arm", "lenght_m = 0.23"), "unknown key(s) in [arm]: lenght_m", id="extra-mistyped-key"),
    # a mistyped required key: reported as the correct key missing (the loader reads before it lists leftovers)
    pytest.param(rename_key("arm", "length_m", "lenght_m"), "arm.length_m is missing", id="mistyped-key"),
    pytest.param(add_key("[[rotors]]", "azimuth = 90.0"), "unknown key(s) in [rotors[0]]: azimuth",
                 id="unknown-rotor-key"),
    pytest.param(add_key("", "colour = \"red\""), "unknown key(s) in the top level: colour", id="unknown-top-key"),
    # inconsistent values
    pytest.param(set_key("", "total_mass_kg", "0.4"), "total_mass_kg (0.4) is not more than", id="mass-too-small"),
    pytest.param(set_key("rotor", "lift_coefficient_n_s2", "1.5e-5"),
                 "rotor.lift_coefficient_n_s2 and rotor.hover_speed_rad_s", id="k_L-vs-hover"),
    pytest.param(set_key("rotor", "hover_speed_rad_s", "650.0"),
                 "rotor.lift_coefficient_n_s2 and rotor.hover_speed_rad_s", id="hover-vs-k_L"),
    pytest.param(set_key("rotor", "max_speed_rad_s", "600.0"), "rotor.max_speed_rad_s must exceed", id="max-speed"),
    pytest.param(set_key("arm", "wall_thickness_m", "0.009"), "arm.wall_thickness_m is more than half",
                 id="wall-too-thick"),
    pytest.param(set_key("arm", "root_radius_m", "0.2"), "arm.root_radius_m must be near", id="root-off-body"),
    pytest.param(set_key("blade", "thickness_m", "0.03"), "blade.thickness_m exceeds blade.chord_m",
                 id="blade-thicker-than-chord"),
    pytest.param(set_key("arm", "damping_ratio", "[0.02]"), "arm.damping_ratio must be a list of 2",
                 id="damping-too-short"),
    pytest.param(set_key("blade", "damping_ratio", "[0.01, 0.01, 0.01]"), "blade.damping_ratio must be a list of 2",
                 id="damping-too-long"),
    pytest.param(set_key("landing_gear", "feet_m", "[[0.09, 0.09, -0.15], [-0.09, 0.09, -0.15], [0.0, -0.09, 0.0]]"),
                 "landing_gear.feet_m must have at least one foot below", id="feet-above-body"),
    pytest.param(set_key("[[rotors]]", "number", "5", 3), "rotors[].number must be 1, 2, 3, 4", id="rotor-number-5"),
    pytest.param(set_key("[[rotors]]", "number", "1", 3), "rotors[].number must be 1, 2, 3, 4", id="rotor-number-dup"),
    pytest.param(set_key("[[rotors]]", "number", "0", 3), "rotors[3].number must be at least 1", id="rotor-number-0"),
    pytest.param(drop_table("[[rotors]]", 3), "rotors must be a list of exactly four", id="three-rotors"),
    pytest.param(duplicate_table("[[rotors]]", 3), "rotors must be a list of exactly four", id="five-rotors"),
    # not TOML at all
    pytest.param(set_key("arm", "length_m", "0.23 0.24"), "not valid TOML", id="toml-syntax"),
    pytest.param(add_key("arm", "modes = 3"), "not valid TOML", id="toml-duplicate-key"),
]


@pytest.mark.parametrize("edit, message", BAD_FILES)
def test_bad_vehicle_file_is_rejected_naming_file_and_field(tmp_path, edit, message):
    # Loader contract: a VehicleError whose message starts with the file path and names the offending field.
    path = write_edited(tmp_path, edit)
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    text = str(info.value)
    assert text.startswith(f"{path}: "), text
    assert message in text, text


def test_toml_syntax_error_names_the_line(tmp_path):
    # For a syntax error "the field" is its position: tomllib's message carries the (1-based) line number.
    edit = set_key("arm", "length_m", "0.23 0.24")
    path = write_edited(tmp_path, edit)
    line = 1 + next(i for i, s in enumerate(path.read_text().splitlines()) if s.startswith("length_m = 0.23 0.24"))
    with pytest.raises(VehicleError, match=rf"not valid TOML: .*\(at line {line}, column"):
        load_vehicle(path)


def test_missing_file_is_a_vehicle_error_naming_the_path(tmp_path):
    path = tmp_path / "no_such_vehicle.toml"
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    assert str(path) in str(info.value)
    assert "cannot read vehicle file" in str(info.value)


def test_directory_instead_of_file_is_a_vehicle_error(tmp_path):
    with pytest.raises(VehicleError, match="cannot read vehicle file"):
        load_vehicle(tmp_path)


def test_non_utf8_file_is_a_vehicle_error_naming_the_path(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe" + XSF.read_bytes())
    with pytest.raises(VehicleError, match=re.escape(str(path))):
        load_vehicle(path)


def test_top_level_field_is_named_without_a_leading_dot(tmp_path):
    load_vehicle(XSF)  # precondition: the shipped file loads (else a VehicleError, reported as a real failure)
    path = write_edited(tmp_path, drop_key("", "total_mass_kg"))
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    assert str(info.value) == f"{path}: total_mass_kg is missing"


# ----------------------------------------------------------------------------------------------------------------
# Vehicle.with_changes: a modified copy, re-checked for cross-field consistency (_check_vehicle)


def test_with_changes_returns_a_modified_copy():
    v = load_vehicle(XSF)
    stiff = v.with_changes(arm={"youngs_modulus_pa": 1.15e11})
    assert stiff.arm.youngs_modulus_pa == 1.15e11
    assert v.arm.youngs_modulus_pa == 1.15e9  # frozen original untouched
    assert stiff.arm.length_m == v.arm.length_m and stiff.blade == v.blade and stiff.rotors == v.rotors
    # EI scales with E exactly (same tube)
    assert rel(stiff.arm.bending_stiffness_nm2, 100.0 * v.arm.bending_stiffness_nm2) < 1e-12


@pytest.mark.parametrize(
    "changes, message",
    [
        # 4 x (arm + 1 kg at the tip) is more than the 2.2 kg total
        pytest.param({"arm": {"tip_mass_kg": 1.0}}, "no mass is left for the central body", id="tip-mass"),
        pytest.param({"total_mass_kg": 0.3}, "total_mass_kg (0.3) is not more than", id="total-mass"),
        pytest.param({"rotor": {"hover_speed_rad_s": 700.0}}, "rotor.lift_coefficient_n_s2", id="hover-speed"),
        pytest.param({"arm": {"wall_thickness_m": 0.009}}, "arm.wall_thickness_m is more than half", id="wall"),
    ],
)
def test_with_changes_rechecks_consistency(changes, message):
    # with_changes re-runs the cross-field check only (not the per-field sign/finiteness checks of the loader).
    v = load_vehicle(XSF)
    with pytest.raises(VehicleError, match=re.escape(message)):
        v.with_changes(**changes)

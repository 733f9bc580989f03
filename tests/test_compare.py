"""``compare`` (paper section 3, Figs. 5-7): missions/hover.plan flown on the flexible and the rigid model at seed 0
(seed 0 lands and disarms with the built-in firmware), recorded into one .rrd and drawn into a PNG; the PNG's data
checked against both runs.

How the data are checked, and why so:

- the arrays behind the PNG (the ``.npz`` beside it, and every line of the figure) equal ``Comparison.arrays()``
  exactly: they are the same numbers;
- each run's arrays equal its rows in the recording (the Recorder logs the same ``State`` objects, float64): exact;
- the rigid run's arrays equal a separate ``fly_mission(..., csv_path=...)`` run at the same seed, row for row: fly is
  deterministic for a seed (tests/test_clients.py), so this shows that compare flies the same mission as ``fly``.
  Tolerance: the CSV holds 9 significant digits (``%.9g``), so 1e-8 relative (positions: 1e-8 m absolute, for the
  values near 0).  The rigid model is used for the separate run because it flies in ~6 s against ~40 s for the
  flexible one on the 2-core machine; both runs of compare go through the same code.
"""

from __future__ import annotations

import csv
import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from .rrd import column, read_rrd, temporal_rows, verify
from xsf_sitl.commands.cli import main as cli_main
from xsf_sitl.commands.compare import (
    AXES,
    MODELS,
    ROTOR_COLORS,
    common_instants,
    compare_mission,
    comparison_figure,
    differences,
)
from xsf_sitl.commands.fly import fly_mission
from xsf_sitl.recording.recorder import TIMELINE
from xsf_sitl.vehicle import load_vehicle
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S

ROOT = Path(__file__).resolve().parents[1]
HOVER = ROOT / "missions" / "hover.plan"
SEED = 0
CSV_RTOL = 1e-8  # %.9g in the CSV: 9 significant digits
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(ROOT / "vehicles" / "xsf.toml")


@pytest.fixture(scope="module")
def compared(vehicle, tmp_path_factory):
    """compare missions/hover.plan --seed 0 --record compare.rrd --png compare.png, and the files read back."""
    root = tmp_path_factory.mktemp("compare")
    rrd, png = root / "compare.rrd", root / "compare.png"
    result = compare_mission(vehicle, HOVER, seed=SEED, record={"path": rrd}, png=png, quiet=True)
    return SimpleNamespace(result=result, rrd=rrd, png=png, npz=png.with_suffix(".npz"), chunks=read_rrd(rrd))


@pytest.fixture(scope="module")
def rigid_csv(vehicle, tmp_path_factory) -> tuple[object, dict[str, np.ndarray]]:
    """A separate ``fly`` of the same mission on the rigid model at the same seed, with its CSV (columns by name)."""
    path = tmp_path_factory.mktemp("fly") / "rigid.csv"
    summary = fly_mission(vehicle, HOVER, "rigid", SEED, csv_path=str(path), quiet=True)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, values = rows[0], np.array(rows[1:], dtype=float)
    return summary, {name: values[:, i] for i, name in enumerate(header)}


def test_both_models_fly_the_mission_at_the_same_seed(compared):
    result = compared.result
    assert list(result.summaries) == list(MODELS) == ["flexible", "rigid"]
    for model, summary in result.summaries.items():
        assert summary.model == model and summary.seed == SEED
        assert summary.completed, summary.text()
        run = result.runs[model]
        assert run.time_s[0] < 0.01 and np.all(np.diff(run.time_s) > 0)
        assert run.displacement_m[:, 2].max() > 1.3  # hover.plan climbs to 1.5 m
    assert result.completed


def test_png_is_a_valid_figure(compared):
    data = compared.png.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    length, kind, width, height = struct.unpack(">I4sII", data[8:24])
    assert kind == b"IHDR" and (width, height) == (1800, 1000)  # figsize 18 x 10 in at 100 dpi
    assert len(data) > 80_000  # five drawn panels (a blank 1800 x 1000 canvas is ~10 kB)
    import matplotlib.image
    from matplotlib.colors import to_rgb

    pixels = matplotlib.image.imread(compared.png)[..., :3]
    assert pixels.shape[:2] == (1000, 1800)
    for color in ROTOR_COLORS:  # each rotor's traces are drawn (0.08: anti-aliasing blends the line edges)
        assert (np.abs(pixels - np.array(to_rgb(color))).max(axis=-1) < 0.08).sum() > 50, color


def test_png_data_are_the_two_runs(compared):
    result = compared.result
    arrays = result.arrays()
    with np.load(compared.npz) as saved:
        assert set(saved.files) == set(arrays)
        for name, value in arrays.items():
            np.testing.assert_array_equal(saved[name], value, err_msg=name)
    lines = {line.get_gid(): line for ax in comparison_figure(result).axes for line in ax.get_lines()}
    for model in MODELS:
        run = result.runs[model]
        for j in range(4):
            x, y = lines[f"thrust/{model}/rotor{j + 1}"].get_data()
            np.testing.assert_array_equal(x, run.time_s)
            np.testing.assert_array_equal(y, run.thrust_n[:, j])
        for k, axis in enumerate(AXES):
            x, y = lines[f"displacement/{model}/{axis}"].get_data()
            np.testing.assert_array_equal(x, run.time_s)
            np.testing.assert_array_equal(y, run.displacement_m[:, k])
        x, y, z = lines[f"trajectory/{model}"].get_data_3d()
        np.testing.assert_array_equal(np.column_stack([x, y, z]), run.displacement_m)
    x, y, z = lines["path"].get_data_3d()
    np.testing.assert_array_equal(np.column_stack([x, y, -z]), result.path_ned_m)
    # the difference panels: flexible minus rigid at the instants both runs have (both runs exchange every 4 ms
    # from t = 0, so these are the first rows of the shorter run)
    flexible, rigid = result.runs["flexible"], result.runs["rigid"]
    n = min(len(flexible.time_s), len(rigid.time_s))
    np.testing.assert_allclose(flexible.time_s[:n], rigid.time_s[:n], rtol=0, atol=1e-9)
    for j in range(4):
        x, y = lines[f"thrust_difference/rotor{j + 1}"].get_data()
        np.testing.assert_array_equal(x, flexible.time_s[:n])
        np.testing.assert_array_equal(y, flexible.thrust_n[:n, j] - rigid.thrust_n[:n, j])
    for k, axis in enumerate(AXES):
        x, y = lines[f"displacement_difference/{axis}"].get_data()
        np.testing.assert_array_equal(x, flexible.time_s[:n])
        np.testing.assert_array_equal(y, flexible.displacement_m[:n, k] - rigid.displacement_m[:n, k])


def test_runs_equal_their_recordings(compared):
    """Both subtrees, on sim_time; each run's arrays are the first rows of its recorded series (the recording also
    has the states after the trajectory's end, until the firmware disarms)."""
    chunks = compared.chunks
    assert verify(compared.rrd).returncode == 0
    for model in MODELS:
        p = f"/world/{model}"
        for entity in ("info", "vehicle", "vehicle/arms", "vehicle/blades", "trail", "waypoints",
                       "series/position_m", "series/rotor_thrust_n", "series/arm_tip_deflection_mm/arm1"):
            assert f"{p}/{entity}" in chunks, f"{p}/{entity}"
        run = compared.result.runs[model]
        n = len(run.time_s)
        for entity, values in (("rotor_thrust_n", run.thrust_n), ("position_m", run.position_ned_m)):
            entity_chunks = chunks[f"{p}/series/{entity}"]
            assert all(TIMELINE in c.timeline_names for c in entity_chunks if not c.is_static)
            assert temporal_rows(entity_chunks) >= n
            times, recorded = column(entity_chunks, "Scalars:scalars")
            np.testing.assert_allclose(times[:n], run.time_s, rtol=0, atol=1e-9)  # sim_time is in integer ns
            np.testing.assert_array_equal(np.array(recorded[:n]), values, err_msg=f"{p} {entity}")
    assert not any(e.startswith("/world/series") for e in chunks)  # nothing at the top level but the view axes
    assert {e.split("/")[2] for e in chunks if e.startswith("/world/")} == set(MODELS)


def test_rigid_run_equals_a_separate_fly_run(compared, rigid_csv, vehicle):
    summary, rows = rigid_csv
    run = compared.result.runs["rigid"]
    assert summary.completed
    assert len(rows["time_s"]) == len(run.time_s)
    np.testing.assert_allclose(rows["time_s"], run.time_s, rtol=CSV_RTOL)
    for k, axis in enumerate(("north_m", "east_m", "down_m")):
        np.testing.assert_allclose(rows[axis], run.position_ned_m[:, k], rtol=CSV_RTOL, atol=1e-8, err_msg=axis)
    # the thrust is the blade elements' (not in the CSV): against k_L w^2 of the CSV's speeds it is at most 4/3 of
    # it (ground effect, bounded) and not much below (climbs under 2 m/s), and equal to it in the hover between
    k_l = vehicle.rotor.lift_coefficient_n_s2
    for j in range(4):
        hover_law = k_l * rows[f"rotor{j + 1}_speed_rad_s"] ** 2
        ratio = run.thrust_n[1:, j] / np.maximum(hover_law[1:], 1e-9)
        flying = hover_law[1:] > 0.5 * k_l * vehicle.rotor.hover_speed_rad_s**2
        assert np.all((ratio[flying] > 0.8) & (ratio[flying] < 1.34))
        assert abs(np.median(ratio[flying]) - 1.0) < 0.03
    assert summary.max_altitude_m == compared.result.summaries["rigid"].max_altitude_m


def test_differences_printed(compared):
    result = compared.result
    flexible, rigid = result.runs["flexible"], result.runs["rigid"]
    d = differences(flexible, rigid)
    # the common instants, found here by the exchange index instead of by searching the times
    fi = {round(t / EXCHANGE_PERIOD_S): i for i, t in enumerate(flexible.time_s)}
    pairs = [(fi[round(t / EXCHANGE_PERIOD_S)], i) for i, t in enumerate(rigid.time_s)
             if round(t / EXCHANGE_PERIOD_S) in fi]
    ia, ib = map(np.array, zip(*pairs))
    np.testing.assert_array_equal(common_instants(flexible.time_s, rigid.time_s)[0], ia)
    assert d.instants == len(pairs)
    delta = flexible.thrust_n[ia] - rigid.thrust_n[ib]
    np.testing.assert_allclose(d.thrust_rms_n, np.sqrt((delta**2).mean(axis=0)), rtol=1e-12)
    np.testing.assert_array_equal(d.thrust_max_n, np.abs(delta).max(axis=0))
    gap = np.linalg.norm(flexible.displacement_m[ia] - rigid.displacement_m[ib], axis=1)
    assert d.trajectory_max_m == gap.max()
    assert d.thrust_rms_n.max() > 0.0 and d.trajectory_rms_m > 0.0  # two different models do not fly alike
    assert d.max_arm_deflection_m["rigid"] == d.max_blade_deflection_m["rigid"] == 0.0
    assert d.max_arm_deflection_m["flexible"] > 5e-3  # hover alone bends the arm tips 11.5 mm (README)
    text = result.text()
    for model in MODELS:
        assert result.summaries[model].text() in text
    assert f"seed {SEED}" in text.splitlines()[0]
    assert f"{d.thrust_rms_n[0]:.3f}" in text and f"{d.trajectory_rms_m:.3f}" in text
    for heading in ("Fig. 5", "Fig. 6", "Fig. 7", "Max tip deflections"):
        assert heading in text


def test_cli_rejects_bad_arguments_before_flying(tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("not a mission\n")
    assert cli_main(["compare", str(bad), "--quiet"]) == 2
    assert "bad.waypoints" in capsys.readouterr().err
    assert cli_main(["compare", str(HOVER), "--speed", "-1"]) == 2
    assert "--speed" in capsys.readouterr().err

"""``xsf-sitl sweep`` as users run it (``python -m xsf_sitl sweep`` in subprocesses, an embedded local Ray).

References: ``fly --csv`` runs of the same seeds (the sweep runs fly's code path: the same trajectory byte for byte,
``trajectory_sha256`` against the SHA-256 of fly's CSV, and the same summary numbers as fly prints), the tracking
metrics recomputed from fly's CSV by their definitions (xsf_sitl/sweep/flight.py), the firmware's mission storage
limit (firmware_bridge/mission.py: MAX_ITEMS = 500, a larger mission is refused at MISSION_COUNT), and the CLI's
error convention (exit status 2, one line "xsf-sitl: error: ..." on stderr).
"""

from __future__ import annotations

import csv
import hashlib
import math
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from firmware_bridge.params import Params
from xsf_sitl.commands.fly import mission_path
from xsf_sitl.commands.outcome import EXIT_CODES, Outcome
from xsf_sitl.vehicle import default_vehicle_path
from xsf_sitl.wire.geodesy import DEFAULT_HOME
from xsf_sitl.wire.mission_file import find_mission, load_mission

from .helpers import until

MODULE_CMD = [sys.executable, "-m", "xsf_sitl"]
TIMEOUT_S = 300
HOVER_ALTITUDE_M = 1.5  # the take-off and loiter altitude of missions/hover.plan
TRACKED_ABOVE_M = 1.0  # the sweep's tracking metrics take the states this high above the start, as fly's path error
CSV_DIGITS = 1e-7  # fly's CSV holds 9 significant digits: a value recomputed from it agrees to about 1e-8, relative
FIRMWARE_MAX_ITEMS = 500

FOUR_FLIGHTS = """\
mission = "hover"
model = ["flexible", "rigid"]
seeds = "0..1"
"""


def sweep(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*MODULE_CMD, "sweep", *args], capture_output=True, text=True, cwd=cwd, timeout=TIMEOUT_S)


def rows_of(out: Path) -> list[dict]:
    return pq.read_table(out / "flights.parquet").to_pylist()


def by_flight(rows: list[dict]) -> dict[tuple[str, int], dict]:
    return {(r["model"], r["seed"]): r for r in rows}


@pytest.fixture(scope="module")
def four(tmp_path_factory) -> Path:
    """The 4-flight sweep of hover (flexible and rigid, seeds 0 and 1) on an embedded Ray of 2 workers: two
    flights at a time, side by side."""
    folder = tmp_path_factory.mktemp("four")
    (folder / "four.toml").write_text(FOUR_FLIGHTS)
    result = sweep("four.toml", "--workers", "2", "--out", "out", "--quiet", cwd=folder)
    assert result.returncode == EXIT_CODES[Outcome.DONE], result.stderr
    return folder


@pytest.fixture(scope="module")
def fly_runs(tmp_path_factory) -> dict[tuple[str, int], tuple[Path, str]]:
    """``fly hover --csv`` of each of the four flights, two at a time: the CSV and the printed summary."""
    folder = tmp_path_factory.mktemp("fly")
    runs = {}
    flights = [(model, seed) for model in ("flexible", "rigid") for seed in (0, 1)]
    for pair in (flights[:2], flights[2:]):
        started = {}
        for model, seed in pair:
            path = folder / f"{model}-{seed}.csv"
            started[(model, seed)] = (path, subprocess.Popen(
                [*MODULE_CMD, "fly", "hover", "--model", model, "--seed", str(seed), "--csv", str(path), "--quiet"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=folder))
        for flight, (path, process) in started.items():
            stdout, stderr = process.communicate(timeout=TIMEOUT_S)
            assert process.returncode == 0, stderr
            runs[flight] = (path, stdout)
    return runs


def fly_numbers(text: str) -> dict[str, str]:
    """The numbers of fly's summary, as printed."""
    found = re.search(r"flight time (\S+) s, max altitude (\S+) m, path tracking error rms (\S+) m, max (\S+) m\n"
                      r"\s+max arm tip deflection (\S+) mm, max blade tip deflection (\S+) mm", text)
    vibe = re.search(r"vibration \(VIBE x, y, z\) max (\S+), (\S+), (\S+) m/s\^2", text)
    assert found and vibe, text
    names = ("flight_time_s", "max_altitude_m", "path_rms_m", "path_max_m", "arm_mm", "blade_mm")
    return {**dict(zip(names, found.groups())), **dict(zip(("vibe_x", "vibe_y", "vibe_z"), vibe.groups()))}


def row_numbers(row: dict) -> dict[str, str]:
    """The row's values printed as fly prints them (FlySummary.text, VibrationReport.text)."""
    return {
        "flight_time_s": f"{row['flight_time_s']:.1f}", "max_altitude_m": f"{row['max_altitude_m']:.2f}",
        "path_rms_m": f"{row['path_rms_m']:.2f}", "path_max_m": f"{row['path_max_m']:.2f}",
        "arm_mm": f"{1e3 * row['max_arm_deflection_m']:.1f}", "blade_mm": f"{1e3 * row['max_blade_deflection_m']:.1f}",
        "vibe_x": f"{row['vibe_x_m_s2']:.2f}", "vibe_y": f"{row['vibe_y_m_s2']:.2f}",
        "vibe_z": f"{row['vibe_z_m_s2']:.2f}",
    }


def tracking_from_csv(path: Path) -> tuple[float, float]:
    """Attitude error rms (deg) and altitude error max (m) of fly's CSV by their definitions: over the rows higher
    than TRACKED_ABOVE_M above the first row, the tilt acos(1 - 2 (qx^2 + qy^2)); the vertical offset from the
    nearest point of hover's path, which is the vertical line from the start up to HOVER_ALTITUDE_M (its items are
    all above home), so max(0, altitude - HOVER_ALTITUDE_M)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    down0 = float(rows[0]["down_m"])
    tilts, errors = [], []
    for r in rows:
        altitude = down0 - float(r["down_m"])
        if altitude > TRACKED_ABOVE_M:
            qx, qy = float(r["qx"]), float(r["qy"])
            tilts.append(math.acos(min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))
            errors.append(max(0.0, altitude - HOVER_ALTITUDE_M))
    return math.degrees(math.sqrt(sum(t * t for t in tilts) / len(tilts))), max(errors)


def test_hover_mission_is_a_vertical_line() -> None:
    """The premise of tracking_from_csv: hover's planned path (NED from home) is straight above home."""
    path = mission_path(load_mission(find_mission("hover")), DEFAULT_HOME)
    assert abs(path[:, :2]).max() < 1e-6
    assert (-path[:, 2]).max() == HOVER_ALTITUDE_M


def test_four_flights_equal_four_fly_runs(four: Path, fly_runs) -> None:
    rows = rows_of(four / "out")
    assert len(rows) == 4
    assert len({r["pid"] for r in rows}) == 2  # two workers flew them
    flights = by_flight(rows)
    assert set(flights) == set(fly_runs)
    for flight, (path, text) in fly_runs.items():
        row = flights[flight]
        assert row["outcome"] == "done", row["reason"]
        assert row["trajectory_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest(), flight
        assert row_numbers(row) == fly_numbers(text), flight
        attitude, altitude = tracking_from_csv(path)
        assert row["attitude_error_rms_deg"] == pytest.approx(attitude, rel=CSV_DIGITS), flight
        assert row["max_altitude_error_m"] == pytest.approx(altitude, rel=CSV_DIGITS, abs=1e-8), flight
    assert flights[("flexible", 0)]["max_arm_deflection_m"] > 0.0 == flights[("rigid", 0)]["max_arm_deflection_m"]


def test_summary(four: Path) -> None:
    png = four / "out" / "summary.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_failing_flight_is_a_row_and_the_axes_fly_as_fly(tmp_path: Path) -> None:
    """A mission the firmware cannot store is a row with the firmware's reason; the other flight flies, and with
    wind, turbulence, a gust, a vehicle override and a firmware parameter at its default it flies as ``fly`` does
    with the same wind flags and a vehicle file of the same override (the same trajectory, byte for byte)."""
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t48.617222\t2.408611\t0\t1"]
    lines += [f"{i}\t0\t3\t16\t0\t0\t0\t0\t48.617222\t2.408611\t2\t1" for i in range(1, FIRMWARE_MAX_ITEMS + 2)]
    (tmp_path / "too_long.waypoints").write_text("\n".join(lines) + "\n")
    (tmp_path / "fail.toml").write_text(
        'mission = ["hover", "too_long.waypoints"]\nmodel = "rigid"\nwind = [1.0, 0.0, 0.0]\nturbulence = "light"\n'
        'gust = [0.5, 0.0, 0.0, 8.0, 2.0]\nseeds = 3\n'
        '[overrides]\naerodynamics.air_density_kg_m3 = 1.1\n[params]\nMC_ROLL_P = 6.0\n')
    assert Params()["MC_ROLL_P"] == 6.0
    thin_air = f'base = "{default_vehicle_path()}"\naerodynamics.air_density_kg_m3 = 1.1\n'  # ISA: 1.225 kg/m^3
    (tmp_path / "thin_air.toml").write_text(thin_air)
    fly = subprocess.Popen([*MODULE_CMD, "fly", "hover", "--model", "rigid", "--seed", "3", "--wind", "1,0,0",
                            "--turbulence", "light", "--gust", "0.5,0,0,8,2", "--vehicle", "thin_air.toml",
                            "--csv", "fly.csv", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=tmp_path)
    result = sweep("fail.toml", "--workers", "2", "--out", "out", "--quiet", cwd=tmp_path)
    _, fly_stderr = fly.communicate(timeout=TIMEOUT_S)
    assert fly.returncode == 0, fly_stderr
    assert result.returncode == EXIT_CODES[Outcome.MISSION_NOT_COMPLETED], result.stderr
    rows = {r["mission"]: r for r in rows_of(tmp_path / "out")}
    assert rows["too_long"]["outcome"] == "mission_not_completed"
    assert "MISSION_NO_SPACE" in rows["too_long"]["reason"]
    assert "1 not" in result.stdout
    hover = rows["hover"]
    assert hover["outcome"] == "done", hover["reason"]
    columns = ("wind", "turbulence", "gust", "aerodynamics.air_density_kg_m3", "MC_ROLL_P")
    assert [hover[c] for c in columns] == ["1,0,0", "light", "0.5,0,0,8,2", 1.1, 6.0]
    assert hover["trajectory_sha256"] == hashlib.sha256((tmp_path / "fly.csv").read_bytes()).hexdigest()


def test_resume_flies_nothing_twice(four: Path, tmp_path: Path) -> None:
    """A sweep that lost one flight (killed in the air) and has one interrupted: --resume flies those two only, the
    other rows untouched, the new ones the same trajectories; a second --resume flies nothing."""
    shutil.copytree(four, tmp_path, dirs_exist_ok=True)
    table = tmp_path / "out" / "flights.parquet"
    before = by_flight(rows_of(tmp_path / "out"))
    lost, interrupted = ("rigid", 0), ("rigid", 1)
    import pyarrow as pa

    kept = [dict(r, outcome="interrupted") if k == interrupted else r for k, r in before.items() if k != lost]
    pq.write_table(pa.Table.from_pylist(kept), table)

    result = sweep("four.toml", "--workers", "2", "--out", "out", "--quiet", "--resume", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "2 flown now, 2 kept" in result.stdout
    after = by_flight(rows_of(tmp_path / "out"))
    assert set(after) == set(before)
    for flight in set(before) - {lost, interrupted}:
        assert after[flight] == before[flight]
    for flight in (lost, interrupted):
        assert after[flight]["run_id"] != before[flight]["run_id"]
        assert after[flight]["trajectory_sha256"] == before[flight]["trajectory_sha256"]

    again = sweep("four.toml", "--out", "out", "--quiet", "--resume", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "0 flown now, 4 kept" in again.stdout
    assert by_flight(rows_of(tmp_path / "out")) == after


def descendants(pid: int) -> dict[int, str]:
    """The processes under ``pid`` (children, theirs, ...) and their command lines, from /proc."""
    children: dict[int, list[int]] = {}
    commands: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text()
            commands[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (ValueError, OSError):
            continue
        children.setdefault(int(stat.rpartition(")")[2].split()[1]), []).append(int(entry.name))
    found, todo = {}, [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found[child] = commands.get(child, "")
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_keeps_the_ended_flights(tmp_path: Path) -> None:
    """SIGTERM with a flight in the air after the first one's row is written: exit 130, that row kept, the flight
    in the air not, its firmware process gone."""
    (tmp_path / "three.toml").write_text('mission = "hover"\nmodel = "rigid"\nseeds = "0..2"\n')
    process = subprocess.Popen([*MODULE_CMD, "sweep", "three.toml", "--workers", "1", "--out", "out", "--quiet"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    table = tmp_path / "out" / "flights.parquet"

    def firmware() -> list[int]:
        return [pid for pid, cmd in descendants(process.pid).items() if "firmware_bridge.firmware" in cmd]

    assert until(lambda: table.exists() and firmware() or process.poll() is not None, TIMEOUT_S)
    flying = firmware()
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=TIMEOUT_S)
    assert process.returncode == EXIT_CODES[Outcome.INTERRUPTED], stderr
    assert flying and "interrupted" in stderr.splitlines()[-1]
    rows = rows_of(tmp_path / "out")
    assert 1 <= len(rows) < 3 and all(r["outcome"] == "done" for r in rows)
    assert until(lambda: not any(alive(pid) for pid in flying), 10.0)


def test_existing_results_are_not_overwritten(four: Path) -> None:
    result = sweep("four.toml", "--out", "out", cwd=four)
    assert result.returncode == EXIT_CODES[Outcome.BAD_INPUT]
    assert result.stderr.strip().splitlines() == [
        f"xsf-sitl: error: out/flights.parquet exists: --resume to go on with it, or another --out"]


BAD_SPECS = [  # (spec text, the key the error names)
    ('mision = "hover"\n', "mision"),
    ('model = "rigid"\n', "mission"),
    ('mission = "no_such_mission"\n', "mission"),
    ('mission = "hover"\nmodel = ["rigid", "stiff"]\n', "model"),
    ('mission = "hover"\nseeds = "3..1"\n', "seeds"),
    ('mission = "hover"\nseeds = [0, 0]\n', "seeds"),
    ('mission = "hover"\nwind = [1.0, 2.0]\n', "wind"),
    ('mission = "hover"\nturbulence = "gale"\n', "turbulence"),
    ('mission = "hover"\n[overrides]\n"arm.youngs_modulus" = [1e9, 1e10]\n', 'overrides."arm.youngs_modulus"'),
    ('mission = "hover"\n[overrides]\n"arm.youngs_modulus_pa" = [1e9, -1.0]\n', 'overrides."arm.youngs_modulus_pa"'),
    ('mission = "hover"\n[overrides]\n"wing.span_m" = 1.0\n', 'overrides."wing.span_m"'),
    ('mission = "hover"\n[params]\nMC_ROLL_Q = 4.0\n', "params.MC_ROLL_Q"),
    ('mission = "hover"\n[params]\nMC_ROLL_P = [4.0, 400.0]\n', "params.MC_ROLL_P"),
    ('mission = "hover"\n[params]\nMAV_SYS_ID = 3\n', "params.MAV_SYS_ID"),
]


@pytest.mark.parametrize("text, key", BAD_SPECS, ids=[key for _, key in BAD_SPECS])
def test_bad_spec_is_one_line(tmp_path: Path, text: str, key: str) -> None:
    (tmp_path / "bad.toml").write_text(text)
    result = sweep("bad.toml", "--quiet", cwd=tmp_path)
    assert result.returncode == EXIT_CODES[Outcome.BAD_INPUT]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"xsf-sitl: error: bad.toml: {key}: "), result.stderr
    assert result.stdout == ""
    assert not (tmp_path / "sweep-bad").exists()


@pytest.mark.parametrize("text", ["mission = \n", b"\xff\xfe".decode("latin-1")], ids=["not-toml", "not-utf8"])
def test_unreadable_spec_is_one_line(tmp_path: Path, text: str) -> None:
    (tmp_path / "bad.toml").write_text(text, encoding="latin-1")
    result = sweep("bad.toml", cwd=tmp_path)
    assert result.returncode == EXIT_CODES[Outcome.BAD_INPUT]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("xsf-sitl: error: bad.toml: "), result.stderr


@pytest.mark.parametrize("args", [["--address", "10.0.0.1:6379"], ["--workers", "0"]], ids=["address", "workers"])
def test_bad_flags_are_one_line(tmp_path: Path, args: list[str]) -> None:
    (tmp_path / "ok.toml").write_text('mission = "hover"\n')
    result = sweep("ok.toml", *args, cwd=tmp_path)
    assert result.returncode == EXIT_CODES[Outcome.BAD_INPUT]
    assert len(result.stderr.strip().splitlines()) == 1 and result.stderr.startswith("xsf-sitl: error: --")


def test_without_ray_it_names_the_extra(tmp_path: Path) -> None:
    """Ray not importable (None in sys.modules: what an import of a missing package raises, ImportError)."""
    (tmp_path / "ok.toml").write_text('mission = "hover"\n')
    code = ("import sys; sys.modules['ray'] = None; from xsf_sitl.commands.cli import main; "
            "sys.exit(main(['sweep', 'ok.toml']))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                            timeout=TIMEOUT_S)
    assert result.returncode == EXIT_CODES[Outcome.BAD_INPUT]
    assert result.stderr.strip().splitlines() == [
        "xsf-sitl: error: sweep needs Ray and pyarrow (ray is missing): pip install 'xsf-sitl[sweep]'"]


def test_shipped_stiffness_sweep() -> None:
    """sweeps/stiffness.toml: E x {1, 10, 100} x 8 seeds x flexible/rigid (loaded, not flown: 48 flights)."""
    from xsf_sitl.sweep.spec import find_spec, load_spec

    spec = load_spec(find_spec("stiffness"))
    flights = spec.flights()
    assert len(flights) == 3 * 8 * 2
    moduli = sorted({dict(f.overrides)["arm.youngs_modulus_pa"] for f in flights})
    assert moduli == pytest.approx([1.15e9, 1.15e10, 1.15e11])
    assert {f.model for f in flights} == {"flexible", "rigid"} and {f.seed for f in flights} == set(range(8))


def test_a_sweep_on_a_ray_cluster_by_address(tmp_path, four):
    # The README's cluster recipe on this one machine: `ray start --head`, then `--address auto` finds it (the rows
    # are the embedded Ray's for the same flights: the rigid hovers of the four-flight sweep, compared by
    # trajectory), and `ray stop` ends it.
    ray = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    assert ray, "the sweep extra installs Ray's command line"
    (tmp_path / "two.toml").write_text('mission = "hover"\nmodel = "rigid"\nseeds = "0..1"\n')
    started = subprocess.run([ray, "start", "--head", "--port=0", "--num-cpus=2", "--include-dashboard=false"],
                             capture_output=True, text=True, timeout=120)
    try:
        assert started.returncode == 0, started.stderr[-2000:]
        cluster = sweep("two.toml", "--address", "auto", "--out", "cluster", "--quiet", cwd=tmp_path)
    finally:
        subprocess.run([ray, "stop", "--force"], capture_output=True, timeout=120)
    assert cluster.returncode == EXIT_CODES[Outcome.DONE], cluster.stderr[-2000:]
    assert "on Ray at auto" in cluster.stdout
    on_cluster = {r["seed"]: r["trajectory_sha256"] for r in rows_of(tmp_path / "cluster")}
    embedded = {r["seed"]: r["trajectory_sha256"] for r in rows_of(four / "out") if r["model"] == "rigid"}
    assert on_cluster == embedded and len(on_cluster) == 2

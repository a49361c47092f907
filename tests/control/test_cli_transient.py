"""``enginecal transient`` and ``enginecal com build`` through the module's own Typer app."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from enginecal.cli.transient import app
from enginecal.errors import EnginecalError
from enginecal.io import read_table
from enginecal.sim.transient import TRAJECTORY_COLUMNS

runner = CliRunner()


@pytest.fixture(scope="module")
def com_file(tmp_path_factory, com):
    p = tmp_path_factory.mktemp("com") / "com.json"
    com.save(p)
    return p


def test_com_plant_scenario_to_parquet_mdf4_and_json(tmp_path, com_file):
    out = tmp_path / "traj.parquet"
    r = runner.invoke(app, ["transient", "--plant", "com", "--scenario", "spark_step_2000",
                            "--com", str(com_file), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["plant"] == "com" and s["scenario"] == "spark_step_2000" and s["cycles"] == 50
    assert s["wall_time_s"] > 0 and s["final"]["spark_btdc"] == 35.0
    cols = read_table(out)
    for k in TRAJECTORY_COLUMNS:
        assert k in cols, k
    assert len(cols["cycle"]) == 50 and (tmp_path / "traj.png").stat().st_size > 1000
    mf4 = tmp_path / "traj.mf4"
    r = runner.invoke(app, ["transient", "--plant", "com", "--scenario", "throttle_step_3000",
                            "--com", str(com_file), "--out", str(mf4), "--max-cycles", "12"])
    assert r.exit_code == 0, r.output
    m = read_table(mf4)
    assert len(m["torque_nm"]) == 12 and "throttle_deg_cmd" in m


def test_torque_demand_runs_through_the_com_feedforward(tmp_path, com_file):
    r = runner.invoke(app, ["transient", "--plant", "com", "--scenario", "torque_step_1500",
                            "--com", str(com_file), "--max-cycles", "30", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["cycles"] == 30 and s["final"]["throttle_deg_cmd"] != 12.0


@pytest.mark.parametrize("args, field", [
    (["--plant", "boat", "--scenario", "throttle_step_1500"], "plant"),
    (["--scenario", "nosuch"], "scenario"),
    (["--scenario", "throttle_step_1500", "--out", "x.txt"], "out"),
    (["--scenario", "throttle_step_1500", "--max-cycles", "0"], "max-cycles"),
])
def test_bad_options_are_one_line_errors(args, field):
    r = runner.invoke(app, ["transient", *args])
    assert r.exit_code != 0
    assert isinstance(r.exception, EnginecalError)
    assert str(r.exception).startswith(field + ":") and "\n" not in str(r.exception)


def test_hifi_plant_runs_a_few_cycles(tmp_path):
    out = tmp_path / "hf.csv"
    r = runner.invoke(app, ["transient", "--plant", "hifi", "--scenario", "spark_step_2000",
                            "--max-cycles", "2", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["plant"] == "hifi" and s["cycles"] == 2
    cols = read_table(out)
    assert cols["rpm"][0] == pytest.approx(2000.0) and "torque_cyl1_nm" in cols


@pytest.mark.parametrize("args, field", [
    (["--n-fine", "-1"], "n-fine"),
    (["--n-ff", "5000"], "n-ff"),
    (["--maps", "no/such/maps.parquet"], "maps"),
])
def test_com_build_bad_plan_sizes_are_one_line_errors(tmp_path, args, field):
    r = runner.invoke(app, ["com", "build", "--out", str(tmp_path / "c.json"), *args])
    assert r.exit_code != 0
    assert isinstance(r.exception, EnginecalError)
    assert str(r.exception).startswith(field) and "\n" not in str(r.exception)

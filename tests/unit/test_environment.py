"""Every result names the numerical environment that decided its rounding."""

from __future__ import annotations

import json
from pathlib import Path

from bitrate_etc import load_experiment, simulate
from bitrate_etc.environment import environment_id, numerical_environment
from bitrate_etc.export import load_simulation, write_simulation
from bitrate_etc.paper import scenario_path


def test_the_environment_names_the_blas_kernel_and_the_versions() -> None:
    import numpy as np
    import scipy

    env = numerical_environment()
    assert env["numpy"] == np.__version__ and env["scipy"] == scipy.__version__
    assert env["python"].count(".") == 2 and env["cpu"]
    assert env["blas"], "threadpoolctl lists no BLAS library"
    for lib in env["blas"]:
        assert lib["library"] and lib["version"] and lib["kernel"], lib
    # a fresh dict each time: a caller's change does not reach the next caller
    env["numpy"] = "changed"
    assert numerical_environment()["numpy"] == np.__version__
    assert environment_id() == environment_id(numerical_environment())
    assert environment_id({"other": 1}) != environment_id()
    # one order whatever the order the process loaded its libraries in
    keys = [(b["library"], b["file"], b["version"]) for b in env["blas"]]
    assert keys == sorted(keys)


def test_result_json_records_the_environment_and_reading_keeps_the_writers(
    tmp_path: Path,
) -> None:
    result = simulate(load_experiment(scenario_path("inst-p12")), horizon=2.0)
    assert dict(result.environment) == numerical_environment()
    write_simulation(result, tmp_path / "run", ["csv"])
    data = json.loads((tmp_path / "run" / "result.json").read_text(encoding="utf-8"))
    assert data["environment"] == numerical_environment()
    # a result read back names the machine that computed it, not the one reading it
    data["environment"] = {**data["environment"], "cpu": "the writer's CPU"}
    (tmp_path / "run" / "result.json").write_text(json.dumps(data), encoding="utf-8")
    assert load_simulation(tmp_path / "run").environment["cpu"] == "the writer's CPU"

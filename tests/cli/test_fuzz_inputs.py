"""Fuzzing the experiment schema and the CLI options (hypothesis): whatever the file or the
option value, ``bitrate-etc`` exits 0, 1 (a run that stopped or whose guarantee failed) or 2
(one line naming the parameter), never with an internal error or a traceback."""

from __future__ import annotations

import copy
import io
import math
import tomllib
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bitrate_etc.cli import main
from bitrate_etc.experiment import toml_value

EXAMPLES = Path(__file__).resolve().parents[2] / "src" / "bitrate_etc" / "examples"
BASES = {
    name: tomllib.loads((EXAMPLES / f"{name}.toml").read_text(encoding="utf-8"))
    for name in ("inst-p12", "delayed-sim1", "delayed-disturbed")
}
#: keys a file may hold beside those of the examples (so that fuzzing reaches them)
EXTRA_KEYS = {
    "performance": ["beta", "Vd0", "V0"],
    "channel": ["T", "T_M", "delay", "rate_bps", "latency", "overhead_bits", "delay_bound"],
    "disturbance": ["omega", "direction", "S", "E", "w0", "hold", "seed"],
    "initial": ["de0", "t0"],
    "simulation": ["grid", "seed", "max_transmissions", "event_rtol", "sensor_period"],
    "controller": ["poles", "lqr", "K"],
    "quantizer": ["kind"],
}

numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.0, 1e-300, 5e-324, 1e308, -1e308, 1e-15, 2, 52, 53, 255]),
)
scalars = st.one_of(
    numbers,
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(["auto", "paper", "T_M", "uniform", "worst", "max", "minimum", "modal"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=10,
)


def _exit_is_clean(args: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(args)
    text = err.getvalue()
    assert rc in (0, 1, 2), (rc, text)
    assert "internal error" not in text, text
    assert "Traceback" not in text, text
    if rc == 2:  # one error line: ours, or click's usage error (Usage, Try, Error)
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        ours = [ln for ln in lines if ln.startswith("bitrate-etc: error: ")]
        usage = [ln for ln in lines if ln.startswith("Error: ")]
        assert (len(ours), len(usage)) in ((1, 0), (0, 1)), text
        if ours:
            assert lines == ours, text
    return rc, text


@st.composite
def experiments(draw: Any) -> str:
    """An example file with a few keys replaced, removed or added (any value)."""
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    data.setdefault("simulation", {})["horizon"] = 2.0  # keep the accepted runs short
    for _ in range(draw(st.integers(1, 3))):
        section = draw(st.sampled_from(sorted({*data, *EXTRA_KEYS} - {"title"})))
        table = data.setdefault(section, {}) if section != "schema_version" else None
        if table is None or not isinstance(table, dict):
            data[section] = draw(values)
            continue
        keys = sorted({*table, *EXTRA_KEYS.get(section, [])})
        key = draw(st.sampled_from(keys)) if keys else draw(st.text(min_size=1, max_size=5))
        action = draw(st.sampled_from(["set", "set", "set", "delete", "scale"]))
        if action == "delete":
            table.pop(key, None)
        elif action == "scale" and isinstance(table.get(key), list):
            factor = draw(st.sampled_from([1e-300, 1e-8, -1.0, 1e8, 1e300]))
            table[key] = _scale(table[key], factor)
        else:
            table[key] = draw(values)
    if draw(st.booleans()):
        data["schema_version"] = draw(st.one_of(st.integers(-3, 3), scalars))
    return _dump(data)


def _scale(v: Any, factor: float) -> Any:
    if isinstance(v, list):
        return [_scale(x, factor) for x in v]
    if isinstance(v, int | float) and not isinstance(v, bool):
        return v * factor
    return v


def _dump(data: dict[str, Any]) -> str:
    lines = [f"{k} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{_key(k)}]")
            lines += [f"{_key(kk)} = {_toml(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _key(k: str) -> str:
    return k if k.isidentifier() else toml_value(k)


def _toml(v: Any) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_toml(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, str):
        return toml_value(v.replace("\n", " ").replace("\r", " "))
    return toml_value(v)


_FUZZ = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)


@_FUZZ
@given(text=experiments(), command=st.sampled_from(["design", "simulate"]))
def test_any_experiment_file_exits_cleanly(tmp_path_factory: Any, text: str, command: str) -> None:
    path = tmp_path_factory.mktemp("fuzz") / "exp.toml"
    path.write_text(text, encoding="utf-8")
    _exit_is_clean([command, str(path)])


option_values = st.one_of(
    st.integers(min_value=-(2**64), max_value=2**64).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=6),
    st.sampled_from(["0", "-5", "1e308", "nan", "inf", "-inf", "", "1e-320", "3.5"]),
)


@_FUZZ
@given(
    option=st.sampled_from(["--grid", "--horizon"]),
    value=option_values,
    name=st.sampled_from(["inst-p12", "delayed-sim1"]),
)
def test_any_simulate_option_exits_cleanly(option: str, value: str, name: str) -> None:
    args = ["simulate", str(EXAMPLES / f"{name}.toml"), option, value]
    if option == "--grid":
        args += ["--horizon", "2"]
    elif _finite_above(value, 2.0):
        return  # an ordinary long run: not what this fuzzes
    _exit_is_clean(args)


@_FUZZ
@given(
    option=st.sampled_from(["--n-max", "--seed", "--horizon", "--families", "--workers"]),
    value=option_values,
)
def test_any_campaign_option_exits_cleanly(tmp_path_factory: Any, option: str, value: str) -> None:
    # --plants 0 is refused after every other option is checked: nothing runs
    out = tmp_path_factory.mktemp("campaign") / "c"
    _exit_is_clean(["campaign", "--plants", "0", "--out", str(out), option, value])


def _finite_above(value: str, limit: float) -> bool:
    try:
        x = float(value)
    except ValueError:
        return False
    return math.isfinite(x) and x > limit

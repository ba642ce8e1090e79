"""Bad input is answered, never crashed on: exit 2, one line naming the culprit, no traceback."""

from __future__ import annotations

import importlib
import re

import pytest

P12 = "inst-p12"
DELAYED = "delayed-disturbed"


def _edit(text: str, key: str, line: str | None) -> str:
    """Replace the line that sets ``key`` (first match) by ``line`` (None: delete it)."""
    pat = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
    assert pat.search(text), key
    return pat.sub(line if line is not None else "", text, count=1)


# (id, base scenario, key to edit, new line, words the message must contain)
CASES = [
    ("unknown-key", P12, "a", "a = 1.2\nfoo = 3", ["unknown key", "performance.foo", "sigma"]),
    ("misspelt-key", P12, "pbar", "pbr = 12", ["`channel.pbr`", "did you mean `channel.pbar`?"]),
    ("string-number", P12, "pbar", 'pbar = "12"', ["channel.pbar", "without quotes", "'12'"]),
    ("string-in-A", P12, "A", 'A = [["1.0", -2.0], [1.0, 4.0]]', ["plant.A[0][0]", "'1.0'"]),
    ("fractional-pbar", P12, "pbar", "pbar = 12.5", ["channel.pbar", "integer", "12.5"]),
    ("bad-pole", P12, "K", "poles = [-1.0, [-2.0]]", ["controller.poles[1]", "[re, im]"]),
    ("T_M-rule", DELAYED, "T_M", 'T_M = "papr"', ["channel.T_M", "'auto' or 'paper'", "papr"]),
    ("unknown-section", P12, "title", 'title = "x"\n[plnt]\nA = 1', ["unknown key", "plnt"]),
    ("wrong-shape-x0", P12, "x0", "x0 = [6.0, -4.0, 1.0]", ["x0", "3 entries", "expected 2"]),
    ("wrong-shape-A", P12, "A", "A = [[1.0, 0.0, 0.0], [1.0, 4.0, 0.0]]", ["plant.A", "2x3"]),
    ("wrong-type", P12, "pbar", 'pbar = "twelve"', ["channel.pbar", "twelve"]),
    ("missing-key", P12, "Q", None, ["missing", "performance.Q"]),
    ("nan", P12, "x0", "x0 = [nan, -4.0]", ["initial.x0[0]", "finite", "nan"]),
    ("inf", P12, "de0_factor", "de0_factor = inf", ["de0_factor", "finite", "inf"]),
    ("K-not-stabilizing", P12, "K", "K = [[0.0, 0.0]]", ["K", "stabiliz", "2+0j", "3+0j"]),
    ("W-not-positive", P12, "a", "a = 5.0", ["W", "(15a)", "-1.12973"]),
    ("pbar-too-small", P12, "pbar", "pbar = 3", ["pbar", "h_ch(t0)", "356.9", "2**pbar = 8"]),
    ("V-above-Vd", P12, "Vd0_factor", "Vd0 = 10.0", ["V(x(t0)) = 134.333", "V_d(t0) = 10"]),
    (
        "T_M-breaks-A",
        DELAYED,
        "T_M",
        "T_M = 0.5",
        ["T_M = 0.5", "Assumption (A)", "0.00136337"],
    ),
    (
        "delay-breaks-A",
        DELAYED,
        "delay",
        "delay = 0.01",
        ["Delta(t, pbar) = 0.01", "Assumption (A)", "T_M"],
    ),
    ("negative-horizon", P12, "horizon", "horizon = -5.0", ["simulation.horizon", "-5.0"]),
    ("zero-horizon", P12, "horizon", "horizon = 0.0", ["simulation.horizon", "t0"]),
    ("beta-not-positive", P12, "beta_fraction", "beta_fraction = -0.8", ["beta_fraction", "-0.8"]),
    ("sigma-out-of-range", P12, "sigma", "sigma = 1.5", ["performance.sigma", "1.5"]),
    # issue 20: a held-out campaign's hostile files
    ("ragged-A", P12, "A", "A = [[1.0, -2.0], [1.0]]", ["plant.A", "one length", "[1, 2]"]),
    ("empty-A", P12, "A", "A = [[]]", ["plant.A", "one row and one column"]),
    ("schema-version-2", P12, "title", 'title = "x"\nschema_version = 2', ["schema_version", "2"]),
    (
        "lqr-Q-indefinite",
        P12,
        "K",
        "lqr = { Q = [[-1.0, 0.0], [0.0, 1.0]], R = [[1.0]] }",
        ["controller.lqr.Q", "positive semidefinite", "-1"],
    ),
    ("x0-huge", P12, "x0", "x0 = [1e308, -1e308]", ["initial.x0", "overflows binary64"]),
    ("Vd0-factor-huge", P12, "Vd0_factor", "Vd0_factor = 1e308", ["performance.Vd0_factor"]),
    ("de0-factor-huge", P12, "de0_factor", "de0_factor = 1e308", ["initial.de0_factor"]),
    ("nu-huge", DELAYED, "nu", "nu = 1e308", ["disturbance.nu", "(15b)"]),
    ("Vd0-below-V0", DELAYED, "nu", "nu = 1e150", ["V0", "performance.Vd0", "disturbance.nu"]),
]


def _check_one_line(err: str, words: list[str]) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("bitrate-etc: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("command", ["design", "simulate"])
@pytest.mark.parametrize(("case", "base", "key", "line", "words"), CASES, ids=[c[0] for c in CASES])
def test_bad_experiment_exits_2_naming_the_culprit(
    cli, example, tmp_path, command, case, base, key, line, words
):
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit(example(base).read_text(), key, line))
    out = tmp_path / "out"
    args = [command, bad] + (["--out", out] if command == "simulate" else [])
    r = cli(*args)
    assert r.rc == 2, (r.rc, r.err)
    _check_one_line(r.err, words)
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())


def test_not_toml(cli, tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text("this is [not toml\n")
    r = cli("simulate", bad)
    assert r.rc == 2
    _check_one_line(r.err, [str(bad), "not valid TOML", "line 1"])


def test_not_text(cli, tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_bytes(b"\xff\xfe\x00binary")
    r = cli("design", bad)
    assert r.rc == 2
    _check_one_line(r.err, [str(bad)])


def test_missing_file(cli, tmp_path):
    r = cli("design", tmp_path / "nope.toml")
    assert r.rc == 2
    _check_one_line(r.err, ["nope.toml", "no such file"])


def test_debug_shows_the_traceback(cli, example, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_edit(example(P12).read_text(), "pbar", "pbar = 3"))
    r = cli("--debug", "design", bad)
    assert r.rc == 2
    assert "Traceback" in r.err
    assert r.err.strip().splitlines()[-1].startswith("bitrate-etc: error: `pbar` = 3")


@pytest.mark.parametrize("grid", ["0", "-5"])
def test_grid_below_one_exits_2(cli, example, grid):
    r = cli("simulate", example(P12), "--grid", grid)
    assert r.rc == 2, r.err
    _check_one_line(r.err, ["simulation.grid", "--grid", grid])


def test_usage_errors_exit_2(cli):
    for args in (["design", "--bogus", "x"], ["simulate"], ["frobnicate"]):
        r = cli(*args)
        assert r.rc == 2, args
        assert "Traceback" not in r.err


def test_internal_error_exits_1(cli, example, monkeypatch):
    sim = importlib.import_module("bitrate_etc.loop")

    def boom(*a, **k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(sim, "simulate", boom)
    r = cli("simulate", example(P12))
    assert r.rc == 1
    assert "internal error: ZeroDivisionError: a bug" in r.err
    assert "Traceback" not in r.err
    r = cli("--debug", "simulate", example(P12))
    assert r.rc == 1
    assert "Traceback" in r.err


def test_violated_guarantee_exits_1_with_files(cli, example, tmp_path, monkeypatch):
    """A run whose monitors fire is not an input error: exit 1, files still written."""
    import dataclasses

    sim = importlib.import_module("bitrate_etc.loop")

    real = sim.simulate

    def failing(*a, **k):
        r = real(*a, **k)
        return dataclasses.replace(r, status="violation", message="GUARANTEE VIOLATED: test")

    monkeypatch.setattr(sim, "simulate", failing)
    out = tmp_path / "o"
    r = cli("simulate", example(P12), "--out", out)
    assert r.rc == 1
    assert "GUARANTEE VIOLATED" in r.err
    assert (out / "result.json").is_file()

"""Sweep files: validation, expansion, seeds and stable run ids."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from sweep_support import SMALL

from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.sweep import expand_runs, load_sweep, loads_sweep, sample_values
from bitrate_etc.sweep.spec import run_id_of, seed_of


def test_product_expansion_counts_and_order(write_sweep):
    sw = load_sweep(write_sweep())
    runs = expand_runs(sw)
    assert sw.n_runs == len(runs) == 3 * 2 * 3
    assert [r.point for r in runs[:7]] == [0, 0, 0, 1, 1, 1, 2]
    assert (
        runs[0].params["channel.pbar"] == 2 and runs[0].params["performance.beta_fraction"] == 0.5
    )
    assert runs[3].params["performance.beta_fraction"] == 0.8  # the last key varies fastest
    assert len({r.run_id for r in runs}) == len(runs)


def test_zip_mode(write_sweep):
    text = SMALL.replace('mode = "product"', 'mode = "zip"').replace(
        '"performance.beta_fraction" = [0.5, 0.8]', '"performance.beta_fraction" = [0.5, 0.6, 0.8]'
    )
    runs = expand_runs(load_sweep(write_sweep(text)))
    assert len(runs) == 3 * 3
    assert [
        (r.params["channel.pbar"], r.params["performance.beta_fraction"]) for r in runs[::3]
    ] == [
        (2, 0.5),
        (12, 0.6),
        (20, 0.8),
    ]


def test_run_ids_are_stable_and_pinned(write_sweep):
    # The same file gives the same ids on every load; the first id is pinned so that a
    # change of the hashing or seeding rule (which would orphan stored results) is seen.
    a = expand_runs(load_sweep(write_sweep()))
    b = expand_runs(load_sweep(write_sweep()))
    assert [r.run_id for r in a] == [r.run_id for r in b]
    assert a[0].seed == seed_of(2026, (0,))
    assert a[0].run_id == run_id_of(a[0].params, a[0].seed)
    assert (a[0].run_id, a[0].seed) == ("cd313f650f6ae755", 1669736841572013746)
    text = (
        '{"params":{"channel.pbar":2,"initial.x0":[5.79329176634967,-5.203832808290587],'
        '"performance.beta_fraction":0.5},"seed":1669736841572013746}'
    )
    assert a[0].params["initial.x0"] == [5.79329176634967, -5.203832808290587]
    assert hashlib.sha256(text.encode()).hexdigest()[:16] == a[0].run_id


def test_seeds_are_spawned_from_the_root():
    ss = np.random.SeedSequence(2026).spawn(3)
    for i, child in enumerate(ss):
        assert seed_of(2026, (i,)) == int(child.generate_state(1, dtype=np.uint64)[0]) >> 1


def test_common_random_numbers(write_sweep):
    runs = expand_runs(load_sweep(write_sweep()))
    by_rep = {}
    for r in runs:
        by_rep.setdefault(r.replicate, set()).add(tuple(r.params["initial.x0"]))
    assert all(len(v) == 1 for v in by_rep.values())  # same x0 at every grid point
    text = SMALL.replace("seed = 2026", "seed = 2026\ncommon_random_numbers = false")
    runs = expand_runs(load_sweep(write_sweep(text)))
    assert len({tuple(r.params["initial.x0"]) for r in runs}) == len(runs)


def test_samplers_and_reproduction_from_the_seed(write_sweep):
    text = """
base = "paper:inst-p12"
[monte_carlo]
runs = 40
seed = 7
[monte_carlo.sample]
"initial.x0" = { sphere = 7.2 }
"initial.xhat0" = { ball = 0.5, center = [0.1, -0.1] }
"channel.pbar" = { integers = [14, 16] }
"performance.beta_fraction" = { uniform = [0.4, 0.9] }
"disturbance.omega" = { log_uniform = [0.1, 10.0] }
"simulation.bits" = { choice = ["minimum", "max"] }
"""
    sw = load_sweep(write_sweep(text))
    runs = expand_runs(sw)
    for r in runs:
        p = r.params
        assert math.isclose(float(np.linalg.norm(p["initial.x0"])), 7.2, rel_tol=1e-12)
        assert np.linalg.norm(np.subtract(p["initial.xhat0"], [0.1, -0.1])) <= 0.5
        assert p["channel.pbar"] in (14, 15, 16)
        assert 0.4 <= p["performance.beta_fraction"] < 0.9
        assert 0.1 <= p["disturbance.omega"] <= 10.0
        assert p["simulation.bits"] in ("minimum", "max")
        assert sample_values(sw, r.seed) == p  # the recorded seed alone gives the samples
    assert {r.params["channel.pbar"] for r in runs} == {14, 15, 16}  # both ends included


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        (('mode = "product"', 'mode = "zipped"'), "mode"),
        (("[run]", "[run]\nbogus = 1"), "unknown key `run.bogus`"),
        (
            ("runs = 3", "run = 3"),
            r"unknown key `monte_carlo.run` \(did you mean `monte_carlo.runs`",
        ),
        (('"channel.pbar"', '"channel.pbarr"'), r"`channel.pbarr` is not a key.*`channel.pbar`\?"),
        (("[2, 12, 20]", "12"), "`grid.channel.pbar`: Input should be a valid list"),
        (("[2, 12, 20]", "[2, 12, 12]"), "repeats a value"),
        (("box = [[-6.0, 6.0], [-6.0, 6.0]]", "box = [[6.0, -6.0]]"), "lo <= hi"),
        (("box = [[-6.0, 6.0], [-6.0, 6.0]]", "sphere = 1.0, box = [[0.0, 1.0]]"), "exactly one"),
        (('base = "paper:inst-p12"', 'base = "nowhere.toml"'), "no such experiment file"),
        (("runs = 3", "runs = 0"), "runs"),
    ],
)
def test_invalid_sweep_files(write_sweep, patch, message):
    text = SMALL.replace(*patch)
    assert text != SMALL
    with pytest.raises(InvalidExperiment, match=message):
        load_sweep(write_sweep(text))


def test_zip_needs_equal_lengths_and_keys_not_both_swept_and_sampled():
    with pytest.raises(InvalidExperiment, match="one length"):
        loads_sweep(SMALL.replace('mode = "product"', 'mode = "zip"'))
    text = SMALL.replace('"channel.pbar" = [2, 12, 20]', '"initial.x0" = [[1.0, 2.0]]')
    with pytest.raises(InvalidExperiment, match="both swept"):
        loads_sweep(text)


def test_sphere_needs_a_dimension():
    text = SMALL.replace(
        '"initial.x0" = { box = [[-6.0, 6.0], [-6.0, 6.0]] }', '"channel.T" = { sphere = 1.0 }'
    )
    with pytest.raises(InvalidExperiment, match="dimension"):
        loads_sweep(text)

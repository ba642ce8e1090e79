"""Bits counted honestly (issue 13): the frame's header, padding, overhead and tag beside the
scheme's payload, and a rate limit too low for the frames refused."""

from __future__ import annotations

from pathlib import Path

import pytest

import bitrate_etc as be
from bitrate_etc.errors import InfeasibleDesign
from bitrate_etc.network.budget import FramedRateLimited, frame_budget, framed_design
from bitrate_etc.network.launcher import run_network
from bitrate_etc.paper import scenario_path


def _rate_file(tmp_path: Path, rate: float) -> str:
    text = scenario_path("delayed-sim1").read_text()
    text = text.replace("[channel]", f"[channel]\nrate_bps = {rate!r}")
    text = "\n".join(line for line in text.splitlines() if not line.startswith("delay ="))
    path = tmp_path / f"rate-{int(rate)}.toml"
    path.write_text(text)
    return str(path)


def test_frame_budget_of_the_paper_frame() -> None:
    """n = 2, pbar = 20: 40 payload + 8 header bits, 80 of frame; 64 more with a tag."""
    d = be.design_from_experiment(be.load_experiment(scenario_path("delayed-sim1")))
    b = frame_budget(d)
    assert (b.payload_bits, b.header_bits, b.padding_bits, b.overhead_bits) == (40, 8, 0, 80)
    assert b.frame_bits == 128 and b.ack_bits == 80
    assert frame_budget(d, tag_bits=64).frame_bits == 192


def test_a_rate_the_paper_accepts_but_the_frames_do_not_is_refused(tmp_path: Path) -> None:
    """50 kbit/s: n pbar / rate = 0.8 ms <= T_M = 1.1 ms, but the 128-bit frame takes
    2.56 ms; refused, naming the parameter, the rule and the least rate (116364 bit/s)."""
    d = be.design_from_experiment(be.load_experiment(_rate_file(tmp_path, 50000.0)))
    with pytest.raises(InfeasibleDesign, match=r"least rate is 116364 bit/s") as exc:
        framed_design(d)
    assert exc.value.parameter == "channel.rate_bps"
    ok = framed_design(
        be.design_from_experiment(be.load_experiment(_rate_file(tmp_path, 200000.0)))
    )
    assert isinstance(ok.channel, FramedRateLimited)
    assert ok.channel.delay(20) == 128 / 200000.0


def test_the_loop_runs_at_a_rate_the_frames_accept(tmp_path: Path) -> None:
    """200 kbit/s over the four processes: the emulator's rate limit gives every frame its
    framed Δ(p); every monitor holds; the channel's bits are the frames' bits."""
    run = run_network(_rate_file(tmp_path, 200000.0), timeout=30, horizon=10.0)
    assert run.result.success, run.result.message
    bits = run.bits()
    assert bits["data_frame_bits"] == sum(
        80 + 4 * len(tx.packet) for tx in run.result.transmissions
    )
    for rec in run.channel["data"]:
        assert rec["t_left"] - rec["t_send"] == pytest.approx(rec["bits"] / 200000.0, rel=1e-9)

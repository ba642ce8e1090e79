"""``bitrate-etc network``: the four processes on localhost, one run, its files.

:func:`run_network` starts the plant, the sensor, the channel and the controller as
subprocesses (``bitrate-etc node ROLE ...``) on 127.0.0.1 with a fresh session id and the
key, starts the wall clock when every one is ready (the readiness handshake, its own
sealed endpoint), supervises them (every process polled; the first failure stops the
others), and assembles their reports, whatever happened, into the
:class:`~bitrate_etc.result.SimulationResult` of the run
(:func:`bitrate_etc.network.runtime.assemble`), the channel's log and how the run ended.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import pickle
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..result import SimulationResult, Status
from .budget import frame_budget
from .emulator import Faults
from .errors import MessageRefused, NetworkError
from .frame import FrameKey, FrameKind, frame_overhead_bits
from .keys import load_key, new_session
from .link import Link
from .node import ACTUATORS, CLOCKS, check_sampled_recovery
from .recovery import SLOT_POLICIES, within_T_M
from .runtime import NETWORK_FAILURE, PlantCore, RunSpec, assemble, prepare

__all__ = [
    "NetworkOptions",
    "NetworkRun",
    "free_ports",
    "node_command",
    "run_network",
    "write_network",
]

#: real seconds a whole run may take before its processes are killed
RUN_TIMEOUT = 120.0
#: how a frame from the injector's address is refused: by the endpoint, unread
NOT_A_PEER = "not from a configured peer (dropped by the endpoint)"
#: the channel log's columns (one row per frame and direction)
LOG_COLUMNS = (
    "direction",
    "index",
    "t_send",
    "t_start",
    "t_left",
    "bits",
    "fate",
    "delivery_times",
    "flipped_bits",
)


@dataclass(frozen=True)
class NetworkRun:
    """A networked run: its result, the channel's log and the frame accounting."""

    result: SimulationResult
    channel: dict[str, Any]
    controller: dict[str, Any]
    sensor: dict[str, Any]
    options: dict[str, Any] = field(default_factory=dict)
    #: how the run failed (None: every process finished): ``status`` (``crashed``, ``timed
    #: out``), ``first`` (the process that failed first), ``error``, each process's end
    failure: dict[str, Any] | None = None

    @property
    def status(self) -> str:
        """``completed`` (every process finished; the result's status says the rest),
        ``crashed`` or ``timed out``."""
        return "completed" if self.failure is None else str(self.failure["status"])

    def headline(self) -> SimulationResult:
        """The result with a message that says how the run ended: a failed run is STOPPED
        (VIOLATION when a monitor failed before), naming the process that failed first;
        a run whose monitors held while the theorem's premises failed (wall clock:
        ``lateness.theorem_premises_hold`` false; a declared outage) says so instead of
        "all guarantees held"."""
        res = self.result
        if self.failure is not None:
            f = self.failure
            who = "no process failed" if f["first"] is None else f"the {f['first']} failed first"
            broken = [m for m in res.monitors if not m.ok and m.name != NETWORK_FAILURE]
            status = Status.VIOLATION if broken else Status.STOPPED
            end = float(res.trajectory.t[-1])
            missing = f.get("missing_reports") or []
            message = (
                f"NETWORK RUN {str(f['status']).upper()} ({who}: {f['error']}); "
                + (f"no report from the {', '.join(missing)}; " if missing else "")
            ) + (
                "no record of the plant: nothing after t0 is known"
                if f.get("no_data")
                else f"the record up to the failure (t = {end:.6g}): "
                + (
                    "GUARANTEE VIOLATED: " + "; ".join(m.message for m in broken)
                    if broken
                    else "every monitor held until then"
                )
            )
            return dataclasses.replace(
                res,
                status=status,
                message=message,
                summary=dataclasses.replace(res.summary, status=status),
            )
        if not res.success:
            return res
        late, rec = self.lateness(), self.recovery()
        why = []
        if late is not None and not late["theorem_premises_hold"]:
            why.append(
                f"the theorem's premises failed for {len(late['guarantee_suspended'])} frames "
                "(network.json lateness.guarantee_suspended)"
                if late["guarantee_suspended"]
                else "the theorem's premises failed (network.json lateness)"
            )
        if rec is not None and (rec["outages"] or rec["outage_open_at_end"]):
            why.append(
                f"the guarantee was suspended in {len(rec['outages'])} outages"
                + (" (one open at the end)" if rec["outage_open_at_end"] else "")
                + " (network.json recovery.outages)"
            )
        if not why:
            return res
        held = res.message.removeprefix("all guarantees held: ")
        return dataclasses.replace(
            res, message=f"every monitor held ({held}), but " + "; ".join(why)
        )

    def bits(self) -> dict[str, Any]:
        """The bits of the run (every bit on the wire counted): the scheme's payload
        bits (the result's, n·p_k summed), its packet headers, the frame overhead (version,
        kind, seq, CRC-32, tag) and what the channel carried."""
        txs = self.result.transmissions
        tag_bits = int(self.options.get("tag_bits", 0))
        data_frames = self.channel["data"]
        payload = sum(tx.bits for tx in txs)
        header = sum(tx.header_bits for tx in txs)
        return {
            "payload_bits": payload,
            "packet_header_bits": header,
            "frame_overhead_bits_per_frame": frame_overhead_bits(FrameKind.DATA, tag_bits=tag_bits),
            "tag_bits_per_frame": tag_bits,
            "tick_bits_per_frame": int(self.sensor.get("tick_bits", 0)),
            "data_frames": len(data_frames),
            "data_frame_bits": sum(int(r["bits"]) for r in data_frames),
            "ack_frames": len(self.channel["ack"]),
            "ack_frame_bits": sum(int(r["bits"]) for r in self.channel["ack"]),
        }

    def lateness(self) -> dict[str, Any] | None:
        """Wall clock: each DATA frame's real lateness a − (t_k + Δ(p_k)) at the controller
        and a − (t_k + T_M) (simulated seconds), when the plant applied its update (a_k) and
        the delay a_k − t_k; the frames for which Theorem V.4's premises fail, each with why
        (``guarantee_suspended``: a_k − t_k > T_M, an update that reached the plant after
        the slot the decoder used, a sample after the certified crossing). None on the
        virtual clock (every frame arrives at its model time)."""
        if self.options.get("clock") == "virtual":
            return None
        frames = [dict(f) for f in self.controller.get("frames", []) if "lateness" in f]
        if not frames and not self.sensor.get("abandoned"):  # a wall clock run reports
            return None  # its frames given up on even when none was decoded
        late = [float(f["lateness"]) for f in frames]
        jumps = self.sensor.get("late_jumps", [])
        budget = self.sensor.get("lateness_budget")
        act = [float(j["lateness"]) for j in jumps]
        protocol = str(self.sensor.get("protocol", "model"))
        honest = self.options.get("actuator") == "arrival"
        T_M = float(self.options.get("T_M", 0.0))
        suspended = self._suspended(frames, T_M)
        delays = [float(f["applied_delay"]) for f in frames if "applied_delay" in f]
        warning = self._decoding_warning(T_M) if honest and protocol != "slot" else None
        return {
            "protocol": protocol,
            "T_M": T_M,
            "max_delay": max(delays, default=None),
            "guarantee_suspended": suspended,
            "theorem_premises_hold": honest
            and not suspended
            and not self.sensor.get("open_outage", False),
            "warning": warning,
            "frames": frames,
            "max_lateness": max(late, default=None),
            "mean_lateness": sum(late) / len(late) if late else None,
            "max_lateness_vs_T_M": max((float(f["lateness_vs_T_M"]) for f in frames), default=None),
            # the actuator: when the plant applied each x̂ (its a − r_k), and ε(a), the
            # offset of x_e from the encoder's box that the late jump leaves
            "actuator": jumps,
            "actuator_max_lateness": max(act, default=0.0),
            "actuator_late_jumps": len(jumps),
            "max_eps_over_de": max((float(j["eps_over_de"]) for j in jumps), default=0.0),
            "within_budget": (
                not suspended
                if protocol == "slot"
                else budget is not None
                and max(late, default=0.0) <= budget
                and max(act, default=0.0) <= budget
            ),
            "sensor_ready_at": self.sensor.get("ready_at"),
            "sensor_samples": self.sensor.get("samples", []),
            "sensor_period": self.sensor.get("sensor_period"),
            "lateness_budget": budget,
        }

    def _suspended(self, frames: list[dict[str, Any]], T_M: float) -> list[dict[str, Any]]:
        """The frames for which Theorem V.4's premises fail, each with why; ``frames`` (the
        decoded ones) get when the plant applied them and their delay."""
        # the recovery protocol names each update's sequence number (a frame given up on and
        # never decoded leaves the count of updates behind the sequence numbers)
        applied = {int(u.get("seq", u["k"])): u for u in self.sensor.get("plant_applied", [])}
        late_retx = {int(x["seq"]) for x in self.sensor.get("late_retransmissions", [])}
        samples = {int(s["k"]): s for s in self.sensor.get("samples", [])}
        suspended = []
        for f in frames:
            u, smp = applied.get(int(f["seq"])), samples.get(int(f["seq"]))
            if u is None:  # its slot is after the horizon, where the record ends
                continue
            f["plant_arrival"] = u.get("arrival")
            f["applied_at"] = float(u["a"])
            f["applied_delay"] = float(u["a"]) - float(f["t_k"])
            why = []
            if not within_T_M(float(f["t_k"]), f["applied_at"], T_M):
                why.append("a_k - t_k > T_M")
            if u.get("arrival") is not None and float(u["arrival"]) > float(u["r"]):
                why.append("the update reached the plant after the decoder's r_k (x_e off the box)")
            if smp is not None and float(smp["t_k"]) > float(smp["t_star"]):
                why.append("sampled after the certified crossing t*")
            if int(f["seq"]) in late_retx:
                why.append("retransmitted after t_k + T_M")
            if why:
                suspended.append(
                    {
                        "seq": f["seq"],
                        "t_k": f["t_k"],
                        "applied_at": f["applied_at"],
                        "delay": f["applied_delay"],
                        "reasons": why,
                    }
                )
        return suspended + self._abandoned(suspended)

    def _abandoned(self, suspended: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The frames given up on (a RESYNC restored agreement) not in ``suspended``; those
        in it (decoded all the same, their ACK_ATs lost) get the reason added there."""
        txs = {int(t["k"]): t for t in self.sensor.get("transmissions", [])}
        by_seq = {int(x["seq"]): x for x in suspended}
        more = []
        for seq in self.sensor.get("abandoned", []):
            why_abandoned = "abandoned after 1 + retries sends (RESYNC)"
            if int(seq) in by_seq:
                by_seq[int(seq)]["reasons"].append(why_abandoned)
                continue
            t_k = float(txs[int(seq)]["t"]) if int(seq) in txs else math.nan
            more.append(
                {
                    "seq": int(seq),
                    "t_k": t_k,
                    "applied_at": None,
                    "delay": None,
                    "reasons": [why_abandoned],
                }
            )
        return more

    def _decoding_warning(self, T_M: float) -> str:
        """Why an instantaneous design's frames on the honest wall clock suspend the
        guarantee when late."""
        return (
            f"the {self.options.get('trigger')} design decodes at r_k = t_k + Δ(p_k) on the "
            f"honest wall clock: T_M = {T_M!r} admits no lateness, so every late frame "
            "suspends the guarantee; run it as a delayed design (simulation.trigger = "
            "'delayed', Theorem V.4) with channel.T_M above the lateness, which Assumption "
            "(A) bounds by min{Gamma1(1,1), T, T*} (`bitrate-etc design` checks it; "
            "docs/network.md, 'The pbar = 12 scenario on the wall clock')"
        )

    def sync(self) -> dict[str, Any]:
        """The encoder's and the decoder's (x̂(r_k), δ, t_ref) at every acknowledged frame:
        the largest disagreement (relative, :func:`bitrate_etc.kernel.disagreement`) and the
        count of acknowledged frames the decoder has no state for."""
        from ..kernel import disagreement
        from .runtime import EndpointState

        enc = {s.k: s for s in map(EndpointState.from_message, self.sensor.get("states", []))}
        dec = {s.k: s for s in map(EndpointState.from_message, self.controller.get("states", []))}
        worst, missing = 0.0, 0
        for k, e in enc.items():
            if k not in dec:
                missing += 1
                continue
            d = dec[k]
            worst = max(worst, disagreement(e, d))
        return {"acknowledged": len(enc), "max_disagreement": worst, "not_decoded": missing}

    def recovery(self) -> dict[str, Any] | None:
        """The recovery protocol's record (None without it): the outages (intervals from a
        frame's model reception time to the slot at which agreement came back, without the
        paper's guarantee), their recovery times, retransmissions, RESYNCs, refusals by
        reason at both ends, corrupted copies delivered against CRC refusals, injected
        frames and controller restarts."""
        if "outages" not in self.sensor:
            return None
        outages = self.sensor["outages"]
        times = sorted(float(o["recovery_time"]) for o in outages)
        corrupted = sum(  # flipped_bits: the copies' flips joined by ";"
            1 for r in self.channel["data"] for f in str(r["flipped_bits"]).split(";") if f.strip()
        )
        decoded_corrupted = self.controller.get("decoded_corrupted", 0)
        if "decoded_digests" in self.controller:  # the wall clock: by the bytes' CRC-32
            bad = {
                int(x["digest"])
                for x in self.channel.get("sent", [])
                if x.get("direction") == "data" and x.get("corrupted")
            }
            decoded_corrupted = sum(1 for g in self.controller["decoded_digests"] if g in bad)
        return {
            "guarantee_suspended": [[o["start"], o["end"]] for o in outages],
            "outage_open_at_end": self.sensor.get("open_outage", False),
            "outage_open_from": self.sensor.get("open_outage_from"),
            "outages": outages,
            "recovery_time_median": times[len(times) // 2] if times else None,
            "recovery_time_max": times[-1] if times else None,
            "protocol": self.sensor.get("recovery"),
            "retransmissions": self.sensor.get("retransmissions", 0),
            "abandoned": self.sensor.get("abandoned", []),
            "resync_post_condition_unmet": self.sensor.get("resync_unmet", []),
            "controller_refused": self.controller.get("refusals", {}),
            "sensor_refused": self.sensor.get("refused", {}),
            "duplicates_reacknowledged": self.controller.get("duplicates", 0),
            "corrupted_data_copies_delivered": corrupted,
            "corrupted_frames_decoded": decoded_corrupted,
            "late_retransmissions": self.sensor.get("late_retransmissions", []),
            "retransmitted_frames": self._retransmitted(),
            "lost_at_controller": self.channel.get("lost_at_controller", []),
            "injected": self._injected(),
            "restarts": self._restarts(),
            "resync_model_gaps": self.sensor.get("resync_gaps", []),
            "sync": self.sync(),
        }

    def _sim(self, real: float) -> float | None:
        """Simulated time of a real time (``time.time()``) on the wall clock; None else."""
        if self.options.get("clock") != "wall" or self.options.get("epoch") is None:
            return None
        t0, epoch = float(self.options.get("t0", 0.0)), float(self.options["epoch"])
        return t0 + (real - epoch) * float(self.options["speed"])

    def _restarts(self) -> list[dict[str, Any]]:
        """Each controller restart: when the controller was killed and when its successor
        bound the port (real and, on the wall clock, simulated s), its RESYNC_REQUEST, the
        slot of the first frame it decoded (agreement restored: a RESYNC echoing its
        nonce), the recovery time from the kill to that slot, the outages of the sensor
        that overlap it and the monitors that failed after the kill."""
        out = []
        starts = [x for x in self.controller.get("starts", []) if x.get("rejoin")]
        rejoined = [
            f for f in self.controller.get("frames", []) if f.get("rejoined") and "lateness" in f
        ]
        for i, r in enumerate(self.options.get("restarts", [])):
            rec = dict(r)
            st = starts[i] if i < len(starts) else None
            killed = self._sim(float(r["killed_real"])) if "killed_real" in r else None
            rec["killed_at"] = killed
            rec["bound_real"] = None if st is None else st["started"]
            rec["bound_at"] = None if st is None else st["at"]
            if st is not None and "killed_real" in r:
                rec["down_real_s"] = float(st["started"]) - float(r["killed_real"])
            req = self.controller.get("requests", [])
            rec["request_at"] = req[i]["at"] if i < len(req) else None
            first = rejoined[0] if rejoined else None
            rec["restored_by"] = (
                None if first is None else {"seq": first["seq"], "kind": first["kind"]}
            )
            rec["agreement_restored_at"] = None if first is None else first["r_k"]
            rec["recovery_time"] = (
                None if first is None or killed is None else float(first["r_k"]) - killed
            )
            if killed is not None:
                end = math.inf if first is None else float(first["r_k"])
                rec["outages"] = [
                    o
                    for o in self.sensor.get("outages", [])
                    if float(o["end"]) >= killed and float(o["start"]) <= end
                ]
                if self.sensor.get("open_outage_from") is not None:  # never restored
                    rec["outages"].append(
                        {"start": self.sensor["open_outage_from"], "end": None, "open": True}
                    )
                rec["monitors_failed_after_kill"] = [
                    {"name": m.name, "where": m.where}
                    for m in self.result.monitors
                    if not m.ok and (m.where is None or m.where >= killed)
                ]
                rec["monitors_failed_before_kill"] = [
                    {"name": m.name, "where": m.where}
                    for m in self.result.monitors
                    if not m.ok and m.where is not None and m.where < killed
                ]
            out.append(rec)
        return out

    def _injected(self) -> dict[str, Any]:
        """The third process's frames: how many it sent (forged, replayed; per target), what
        each target made of those it read (refused, by reason; ``decoded``/``accepted``
        must never appear), and of those not read: sent after the target's run ended (its
        port closed), while no controller was bound (a restart), or neither (lost with the
        killed process, or in a socket buffer: ``unaccounted``)."""
        inj = self.options.get("injector", {})
        out: dict[str, Any] = {
            "sent": inj.get("sent"),
            "dropped_by_controller": self.controller.get("injected", {}),
            "dropped_by_sensor": self.sensor.get("injected", {}),
        }
        log = inj.get("log")
        if not log:
            return out
        down = [
            (float(r["killed_real"]), float(x["bound_real"]))
            for r, x in zip(self.options.get("restarts", []), self._restarts(), strict=True)
            if x.get("bound_real") is not None and "killed_real" in r
        ]
        port = self.options.get("ports", {}).get("injector")
        for target, got in (("controller", self.controller), ("sensor", self.sensor)):
            sent = [x for x in log if x["target"] == target]
            counts = dict(got.get("injected", {}))
            # the endpoint drops a datagram from an address that is not a peer's unread
            link = self.options.get("links", {}).get(target) or {}
            by_address = int(link.get("refused_sources", {}).get(f"127.0.0.1:{port}", 0))
            if by_address:
                counts[NOT_A_PEER] = by_address
            read = sum(counts.values())
            ended = got.get("ended_real")
            after = sum(1 for x in sent if ended is not None and x["real"] >= float(ended))
            while_down = sum(
                1
                for x in sent
                if any(a <= x["real"] < b for a, b in down)
                and not (ended is not None and x["real"] >= float(ended))
            )
            missing = len(sent) - read
            out[target] = {
                "sent": len(sent),
                "read": counts,
                "not_read_after_end": min(after, max(missing, 0)),
                "not_read_while_down": min(while_down, max(missing - after, 0)),
                "unaccounted": max(0, missing - after - while_down),
                "applied": counts.get("decoded", 0)
                + counts.get("accepted", 0)
                + counts.get("answered", 0),
            }
        return out

    def _retransmitted(self) -> list[dict[str, Any]]:
        """Wall clock: each frame sent more than once, with its first send, the arrival of
        the copy the controller decoded and the recovery time between (simulated s), and its
        slot's delay r_k − t_k against T_M."""
        sends = self.sensor.get("sends", {})
        decoded = {int(f["seq"]): f for f in self.controller.get("frames", []) if "lateness" in f}
        out = []
        for k, times in sends.items():
            if len(times) < 2:
                continue
            f = decoded.get(int(k))
            out.append(
                {
                    "seq": int(k),
                    "sends": len(times),
                    "first_send": times[0],
                    "decoded_arrival": None if f is None else f["arrival"],
                    "recovery_time": None if f is None else f["arrival"] - times[0],
                    "delay": None if f is None else f["delay"],
                }
            )
        return out

    def rates(self) -> dict[str, float]:
        """The DATA bit rate over the run (all DATA and RESYNC frames' bits / the run's
        length), with the tag and without it (the tag's bits removed)."""
        span = float(self.options.get("horizon", 0.0)) - float(self.options.get("t0", 0.0))
        bits = sum(int(r["bits"]) for r in self.channel["data"])
        tag = int(self.options.get("tag_bits", 0)) * len(self.channel["data"])
        if span <= 0:
            return {}
        return {"data_bit_rate": bits / span, "data_bit_rate_untagged": (bits - tag) / span}

    def declared(self) -> list[dict[str, Any]]:
        """The intervals the run declared without the paper's guarantee, in time order: the
        recovery protocol's outages (``recovery.outages``; ``end`` None when still open at
        the end) and, on the wall clock, each frame whose premises failed
        (``lateness.guarantee_suspended``), from its event t_k to its jump (None: never
        applied)."""
        out: list[dict[str, Any]] = []
        rec = self.recovery()
        for o in [] if rec is None else rec["outages"]:
            end = o.get("end")
            out.append({"kind": "outage", "seq": o.get("seq"), "start": o["start"], "end": end})
        start = self.sensor.get("open_outage_from")
        if rec is not None and rec["outage_open_at_end"] and start is not None:
            # (a report without its start declares nothing: its failures stay undeclared)
            out.append({"kind": "outage open at the end", "seq": None, "start": start, "end": None})
        late = self.lateness()
        for f in [] if late is None else late["guarantee_suspended"]:
            if math.isfinite(f["t_k"]):
                out.append(
                    {
                        "kind": "suspended frame",
                        "seq": f["seq"],
                        "start": f["t_k"],
                        "end": f["applied_at"],
                        "reasons": f["reasons"],
                    }
                )
        return sorted(out, key=lambda d: float(d["start"]))

    def judged(self) -> dict[str, Any]:
        """Each failed monitor judged against the :meth:`declared` intervals: its first
        violation (``Monitor.first``; its ``where`` when the monitor keeps only a running
        maximum), the declared interval that contains it or began last before it, and the
        failures with no declared interval at or before them (``undeclared``: a guarantee
        broken while the run claimed it, which no fault of the channel explains)."""
        declared = self.declared()
        failures, undeclared = [], []
        for m in self.result.monitors:
            if m.ok:
                continue
            t = m.first if m.first is not None else m.where
            before = [] if t is None else [d for d in declared if float(d["start"]) <= t]
            last = before[-1] if before else None
            during = last is not None and (last["end"] is None or t <= last["end"])
            relation = "during" if during else "after" if last else "none before"
            failures.append(
                {
                    "name": m.name,
                    "first": t,
                    "exact": m.first is not None,
                    "relation": "undated" if t is None else relation,
                    "interval": last,
                }
            )
            if last is None:  # undated, or nothing declared before it
                undeclared.append(m.name)
        return {"declared": declared, "failures": failures, "undeclared": undeclared}

    def summary(self) -> dict[str, Any]:
        return {
            "run": {"status": self.status, "failure": self.failure},
            "links": self.options.get("links", {}),
            "judged": self.judged(),
            "recovery": self.recovery(),
            "rates": self.rates(),
            "lateness": self.lateness(),
            "bits": self.bits(),
            "options": self.options,
            "refused": self.controller.get("refused", []),
            "after_horizon": self.channel.get("after_horizon", []),
        }


def free_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` UDP ports the system says are free on ``host`` now."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def node_command(role: str, args: list[str]) -> list[str]:
    """The command line of ``bitrate-etc node ROLE ARGS`` with this interpreter."""
    return [
        sys.executable,
        "-c",
        "import sys; from bitrate_etc.cli import main; sys.exit(main())",
        "node",
        role,
        *args,
    ]


#: how a killed controller comes back: a new process, or one started and warmed up ahead
RESTARTS = ("cold", "standby")


@dataclass(frozen=True)
class NetworkOptions:
    """The options of a networked run (:func:`run_network`), checked when made (each
    refusal a :class:`~bitrate_etc.network.errors.NetworkError` naming its option). The
    command line (``bitrate-etc network``) builds one from its flags.

    ``recovery`` (default: on when a fault is configured, frames are injected or the
    controller is killed) runs the recovery protocol (:mod:`bitrate_etc.network.recovery`);
    off, the virtual clock's protocol is idle (no deadline, ACK frames) and the wall clock
    runs lossless. ``inject`` > 0 starts a fifth process that sends that many forged and
    that many replayed frames (seed ``inject_seed``) to the sensor and the controller.
    ``kill_controller_after`` = N: the controller is killed (SIGKILL) once it has decoded N
    frames and another takes over with ``--rejoin``; it resynchronises by RESYNC_REQUEST.
    ``restart``: ``"cold"``, the new controller is started after the kill (its imports and
    warm-up are part of the outage), or ``"standby"``, it was started with the others and
    waits, warmed up, for the launcher's ``go`` after the kill (the outage is the protocol's).
    ``lookahead`` (wall clock): the sampled sensor's lateness budget L in simulated seconds
    (None: :func:`~bitrate_etc.network.node.lookahead_of`'s default, 4 ms real, about
    the 95th percentile of the measured lateness, times the speed). ``actuator`` (wall
    clock): ``"arrival"``, the plant applies each x̂ when it really arrived (the honest
    trajectory), or ``"model"``, at its model reception time r_k. ``slot_policy`` (wall
    clock, a delayed design, ``actuator="arrival"``): the slot the controller decodes each
    frame at, ``"latest"`` (the last slot r ≤ t_k + T_M still ahead of it) or ``"earliest"``
    (:func:`~bitrate_etc.network.recovery.choose_slot`). ``timeout``: real seconds before
    the run's processes are stopped."""

    clock: str = "virtual"
    speed: float = 1.0
    key_file: str | None = None
    faults: Faults = field(default_factory=Faults)
    channel_seed: int = 0
    seed: int | None = None
    horizon: float | None = None
    timeout: float = RUN_TIMEOUT
    recovery: bool | None = None
    inject: int = 0
    inject_seed: int = 0
    kill_controller_after: int | None = None
    restart: str = "cold"
    lookahead: float | None = None
    actuator: str = "arrival"
    slot_policy: str = "latest"

    def __post_init__(self) -> None:
        if self.faults is None:  # run_network(faults=None): no faults
            object.__setattr__(self, "faults", Faults())
        _check_options(self)
        if (self.inject > 0 or self.kill_controller_after is not None) and not self.recovering:
            raise NetworkError(
                "injected frames and a controller restart need the recovery protocol "
                "(recovery=True)",
                parameter="recovery",
            )

    @property
    def recovering(self) -> bool:
        """Whether the run's recovery protocol is on (``recovery``, else its default)."""
        if self.recovery is not None:
            return self.recovery
        return self.faults.any or self.inject > 0 or self.kill_controller_after is not None


def _check_options(o: NetworkOptions) -> None:
    """The options of :func:`run_network` in their ranges, each refusal naming it."""
    choices = {
        "clock": (o.clock, CLOCKS),
        "actuator": (o.actuator, ACTUATORS),
        "slot_policy": (o.slot_policy, SLOT_POLICIES),
        "restart": (o.restart, RESTARTS),
    }
    for name, (value, allowed) in choices.items():
        if value not in allowed:
            raise NetworkError(
                f"`{name}` = {value!r} must be one of {', '.join(allowed)}", parameter=name
            )
    if not (math.isfinite(o.speed) and o.speed > 0):
        raise NetworkError(
            f"`speed` = {o.speed!r} must be a positive number of simulated s per real s",
            parameter="speed",
        )
    if o.inject < 0:
        raise NetworkError(f"`inject` = {o.inject!r} must be >= 0 frames", parameter="inject")
    if o.kill_controller_after is not None and o.kill_controller_after < 1:
        raise NetworkError(
            f"`kill_controller_after` = {o.kill_controller_after!r} must be >= 1 decoded frame",
            parameter="kill_controller_after",
        )


def run_network(
    experiment: str, options: NetworkOptions | None = None, /, **overrides: Any
) -> NetworkRun:
    """Run ``experiment`` over localhost UDP with four processes; return the run.

    ``options`` (:class:`NetworkOptions`; default: its defaults), with ``overrides`` (its
    fields by name: ``run_network(path, clock="wall", speed=8.0)``) replaced in it.

    Raises :class:`~bitrate_etc.network.errors.NetworkError` when an option is out of its
    range, :class:`~bitrate_etc.network.errors.KeyFileError` for a bad key file (before any
    process starts). A run in which a process fails or that exceeds ``timeout`` real
    seconds is returned all the same, with :attr:`NetworkRun.failure` (how, the process that
    failed first) and the record up to the failure; its processes are stopped (SIGTERM,
    then SIGKILL)."""
    base = NetworkOptions() if options is None else options
    opts = dataclasses.replace(base, **overrides) if overrides else base
    return _Launch(experiment, opts).run()


#: the peers each process of the loop is given
_PEERS: dict[str, tuple[str, ...]] = {
    "plant": ("sensor", "controller"),
    "sensor": ("plant", "channel"),
    "channel": ("sensor", "controller"),
    "controller": ("channel", "plant"),
}


class _Launch:
    """One run of :func:`run_network`: its processes, their supervision and the record."""

    def __init__(self, experiment: str, opts: NetworkOptions) -> None:
        self.experiment, self.opts = experiment, opts
        self.key = load_key(opts.key_file) if opts.key_file is not None else None
        self.session = new_session()
        self.tag_bits = 0 if self.key is None else self.key.tag_bits
        self.spec: RunSpec = prepare(
            experiment, seed=opts.seed, horizon=opts.horizon, tag_bits=self.tag_bits
        )
        check_sampled_recovery(self.spec, opts.clock, opts.recovering)
        if opts.recovering:
            _check_wall_recovery(opts, self.spec)
        self.host = "127.0.0.1"
        roles = ("plant", "sensor", "controller", "channel")
        self.ports = dict(zip(roles, free_ports(4), strict=True))
        self.peers = dict(_PEERS)
        self.roles = ["plant", "controller", "channel", "sensor"]
        if opts.inject > 0:
            self.ports["injector"] = free_ports(1)[0]
            self.peers["injector"] = ("sensor", "controller", "channel")  # the channel's tap
            self.roles.append("injector")
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.restarts: list[dict[str, Any]] = []
        self.standby: subprocess.Popen[bytes] | None = None
        self.epoch: float | None = None
        self.deaths: dict[str, tuple[float, int]] = {}
        self.stopped_by: str | None = None
        self.told = 0.0

    def common_args(self) -> list[str]:
        """The options every process is given."""
        o, spec = self.opts, self.spec
        common = ["--clock", o.clock, "--speed", repr(float(o.speed))]
        common += ["--tag-bits", str(self.tag_bits), "--session", self.session.hex()]
        if spec.seed is not None:
            common += ["--seed", str(spec.seed)]
        if o.horizon is not None:
            common += ["--horizon", repr(float(o.horizon))]
        if o.lookahead is not None:
            common += ["--lookahead", repr(float(o.lookahead))]
        common += ["--actuator", o.actuator, "--slot-policy", o.slot_policy]
        return common + (["--recovery"] if o.recovering else [])

    def start(self, role: str, *extra: str, stdin: Any = None, stdout: Any = None) -> Any:
        """Start the process of ``role`` (``extra``: its own flags)."""
        o, host, ports = self.opts, self.host, self.ports
        args = [self.experiment, "--listen", f"{host}:{ports[role]}"]
        for p in self.peers[role]:
            args += ["--peer", f"{p}={host}:{ports[p]}"]
        args += ["--peer", f"launcher={host}:{self.sup.port}"]
        args += ["--report", str(self.work / f"{role}.report"), *self.common_args(), *extra]
        if self.epoch is not None:  # a process started after the start (a cold restart)
            args += ["--epoch", repr(self.epoch)]
        if role != "injector" and o.key_file is not None:
            args += ["--key-file", o.key_file]
        if role == "channel":
            args += [*_fault_args(o.faults), "--channel-seed", str(o.channel_seed)]
            if o.inject > 0:
                args += ["--peer", f"tap={host}:{ports['injector']}"]
        if role == "injector":
            args += ["--inject", str(o.inject), "--inject-seed", str(o.inject_seed)]
        return subprocess.Popen(
            node_command(role, args),
            stdin=stdin,
            stdout=subprocess.DEVNULL if stdout is None else stdout,
            stderr=open(self.work / f"{role}.stderr", "ab"),
        )

    def poll(self) -> list[str]:
        """Poll every process (each one: a dead one behind a live one is seen too); the
        roles that exited with a non-zero code, first seen now or before."""
        for r, p in self.procs.items():
            code = p.poll()
            if code is not None and r not in self.deaths:
                self.deaths[r] = (time.time(), code)
        return [r for r, (_t, c) in self.deaths.items() if c != 0]

    def run(self) -> NetworkRun:
        self.work = Path(tempfile.mkdtemp(prefix="bitrate-etc-network-"))
        self.sup = _Supervisor(
            self.host, self.session, self.key, {r: (self.host, self.ports[r]) for r in self.roles}
        )
        self.t_launch = time.monotonic()
        self.deadline = self.t_launch + self.opts.timeout
        try:
            self.launch()
            self.supervise()
            return _collect(
                self.spec, self.work, self.end(), options=self.record(), roles=[*self.roles]
            )
        finally:
            standby = [] if self.standby is None else [self.standby]
            for proc in [*self.procs.values(), *standby]:
                if proc.poll() is None:  # only the processes this run started
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
            self.sup.close()
            shutil.rmtree(self.work, ignore_errors=True)

    def launch(self) -> None:
        """Every process (and a standby controller), and on the wall clock the readiness
        handshake: t0 once every process is ready."""
        o = self.opts
        for role in self.roles:
            if role == "controller" and o.kill_controller_after is not None:
                # it stops itself at the count, so that the kill below comes at exactly it
                halt = ("--halt-after", str(o.kill_controller_after))
                self.procs[role] = self.start(role, *halt)
            else:
                self.procs[role] = self.start(role)
        if o.kill_controller_after is not None and o.restart == "standby":
            pipe = subprocess.PIPE
            self.standby = self.start(
                "controller", "--rejoin", "--standby", stdin=pipe, stdout=pipe
            )
        if o.clock == "wall":
            loop_roles = [r for r in self.roles if r != "injector"]
            self.epoch, why = self.sup.handshake(loop_roles, self.standby, self.poll, self.deadline)
            if why is not None:
                self.stopped_by = why

    def supervise(self) -> None:
        """Until every process ended, one failed or the run timed out: the controller's
        kill and restart when asked, and its ``finish`` when it missed the channel's."""
        while self.stopped_by is None and any([p.poll() is None for p in self.procs.values()]):
            self.kill_controller()
            procs = self.procs
            if (
                self.restarts
                and procs["controller"].poll() is None
                and all(p.poll() is not None for r, p in procs.items() if r != "controller")
                and time.monotonic() > self.told + 0.5
            ):  # the run ended while the controller was down: it missed the channel's finish
                self.told = time.monotonic()
                self.sup.tell("controller", "finish")
            if self.poll():
                self.stopped_by = "crashed"
            elif time.monotonic() > self.deadline:
                self.stopped_by = "timed out"
            else:
                time.sleep(0.02)

    def kill_controller(self) -> None:
        """Once the controller decoded ``kill_controller_after`` frames: SIGKILL, and a new
        one (cold) or the standby takes over."""
        n, journal = self.opts.kill_controller_after, self.work / "controller.report.journal"
        if n is None or self.restarts or not journal.exists():
            return
        decoded = journal.read_text().count("\n")
        if decoded < n:
            return
        self.procs["controller"].send_signal(signal.SIGKILL)
        self.procs["controller"].wait()
        killed, killed_real = time.monotonic(), time.time()
        if self.standby is not None:
            # a standby that died before it was needed: its exit is the failure
            with contextlib.suppress(NetworkError):
                _take_over(self.standby, self.work, self.epoch)
            self.procs["controller"], self.standby = self.standby, None
        else:
            self.procs["controller"] = self.start("controller", "--rejoin")
        self.restarts.append(
            {
                "mode": self.opts.restart,
                "decoded_before": decoded,
                "killed_at_real_s": killed - self.t_launch,
                "killed_real": killed_real,
                "resumed_real": time.time(),
            }
        )

    def end(self) -> dict[str, Any] | None:
        """The others stopped when one failed (each writes what it has); the standby
        dismissed; how the run failed (None: it did not)."""
        self.poll()
        terminated: set[str] = set()
        standby = [] if self.standby is None else [self.standby]
        if self.stopped_by is not None:
            terminated = {r for r, p in self.procs.items() if p.poll() is None}
            _stop_all([*self.procs.values(), *standby])
            self.poll()
        if self.standby is not None:  # never needed (the run ended before the kill): it exits
            _dismiss(self.standby)
            self.standby = None
        failure = _first_failure(
            self.work, self.procs, self.deaths, self.stopped_by, self.opts.timeout, terminated
        )
        not_ready = self.sup.not_ready
        if failure is not None and not_ready:
            failure["not_ready"] = not_ready
            if failure["first"] is None:
                failure["error"] += (
                    f": the run never started ({', '.join(not_ready)} never said ready)"
                )
        return failure

    def record(self) -> dict[str, Any]:
        """The run's options as network.json records them."""
        o, spec, tag_bits = self.opts, self.spec, self.tag_bits
        return {
            "clock": o.clock,
            "speed": o.speed,
            "channel_seed": o.channel_seed,
            "faults": o.faults.to_dict(),
            "authenticated": self.key is not None,
            "tag_bits": tag_bits,
            "frame_budget": frame_budget(spec.design, tag_bits=tag_bits).to_dict(),
            "frame_budget_untagged": frame_budget(spec.design, tag_bits=0).to_dict(),
            "ports": self.ports,
            "recovery": o.recovering,
            "inject": o.inject,
            "inject_seed": o.inject_seed,
            "restarts": self.restarts,
            "restart": o.restart,
            "epoch": self.epoch,
            "horizon": spec.horizon,
            "t0": spec.design.t0,
            "actuator": o.actuator if o.clock == "wall" else "model",
            "trigger": spec.design.trigger,
            "slot_policy": o.slot_policy,
            "T_M": spec.design.T_M,
            "lookahead": o.lookahead,
        }


#: real seconds the processes of a failed run have to write what they have (SIGTERM)
TERM_GRACE = 5.0
#: real seconds between the launcher's ``start`` and t0: every process is ready by then
START_LEAD = 0.5


def _stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM every live process (each writes its report and status), SIGKILL after
    :data:`TERM_GRACE` s."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        p.send_signal(signal.SIGTERM)
    end = time.monotonic() + TERM_GRACE
    for p in live:
        try:
            p.wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait()


class _Supervisor:
    """The launcher's own endpoint: the readiness handshake (``ready`` from every process,
    then ``start`` with the epoch of t0) and the commands it sends (``finish``), sealed like
    every message of the run (:class:`~bitrate_etc.network.link.Link`)."""

    def __init__(
        self, host: str, session: bytes, key: FrameKey | None, peers: dict[str, Any]
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.port = int(self.sock.getsockname()[1])
        self.peers = peers
        self.link = Link("launcher", peers, session, key)
        #: the processes that had not said ``ready`` when the handshake gave up
        self.not_ready: list[str] = []

    def tell(self, role: str, op: str, **fields: Any) -> None:
        self.sock.sendto(self.link.seal(role, op, fields), self.peers[role])

    def handshake(
        self, roles: list[str], standby: Any, poll: Any, deadline: float
    ) -> tuple[float | None, str | None]:
        """Wait until every process said ``ready`` (the standby: a line on its standard
        output), then send ``start`` with epoch = now + :data:`START_LEAD`; (epoch, None),
        or (None, why) when a process died or the deadline passed first."""
        ready: set[str] = set()
        standby_ready = standby is None
        self.sock.settimeout(0.02)
        while len(ready) < len(roles) or not standby_ready:
            if poll():
                return None, "crashed"
            if time.monotonic() > deadline:
                self.not_ready = [r for r in roles if r not in ready]
                if not standby_ready:
                    self.not_ready.append("standby controller")
                return None, "timed out"
            if not standby_ready and select.select([standby.stdout], [], [], 0)[0]:
                standby_ready = standby.stdout.readline().strip() == b"ready"
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            try:
                msg = self.link.open(data, (str(addr[0]), int(addr[1])))
            except MessageRefused:
                continue
            if msg["op"] == "ready":
                ready.add(str(msg["sender"]))
        epoch = time.time() + START_LEAD
        for _ in range(3):  # loopback does not lose them; the copies are ignored
            for role in roles:
                self.tell(role, "start", epoch=epoch)
            time.sleep(0.005)
        return epoch, None

    def close(self) -> None:
        self.sock.close()


def _check_wall_recovery(o: NetworkOptions, spec: RunSpec) -> None:
    """The recovery protocol on the wall clock runs over the slot protocol only."""
    if o.clock == "virtual" or (o.actuator == "arrival" and spec.design.trigger == "delayed"):
        return
    n = o.kill_controller_after
    asked = [
        f"faults {o.faults.to_dict()}" if o.faults.any else "",
        f"inject = {o.inject}" if o.inject else "",
        f"kill_controller_after = {n}" if n is not None else "",
    ]
    raise NetworkError(
        "on the wall clock the recovery protocol (for "
        f"{', '.join(w for w in asked if w) or 'recovery = True'}) runs over the slot "
        "protocol, which needs a delayed design (Theorem V.4: a late frame is decoded "
        "at a slot r_k <= t_k + T_M, and an instantaneous design has T_M = 0, no room "
        "for a retransmission or a RESYNC) with the honest actuator; `clock` = "
        f"{o.clock!r}, trigger = {spec.design.trigger!r}, T_M = {spec.design.T_M!r}, "
        f"actuator = {o.actuator!r} (use clock = 'virtual', or a delayed design with "
        "actuator = 'arrival')",
        parameter="clock",
    )


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        out: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return out


def _first_failure(
    work: Path,
    procs: dict[str, subprocess.Popen[bytes]],
    deaths: dict[str, tuple[float, int]],
    stopped_by: str | None,
    timeout: float,
    terminated: set[str],
) -> dict[str, Any] | None:
    """How the run failed (None: every process finished): ``crashed`` or ``timed out``,
    the process that failed first (the earliest of the failures the processes recorded,
    ``REPORT.status``, and the deaths the launcher saw without such a record: a process
    killed by a signal writes none; those the launcher stopped, ``terminated``, are not
    failures), its error, and every process's end."""
    ends: dict[str, dict[str, Any]] = {}
    failures: list[tuple[float, str, str]] = []
    for role in procs:
        st = _read_json(work / f"{role}.report.status") or {}
        t_dead, code = deaths.get(role, (math.nan, procs[role].returncode))
        stopped = role in terminated and st.get("status") in (None, "aborted", "running")
        ends[role] = {
            "exit_code": code,
            "status": "stopped by the launcher"
            if stopped
            else st.get("status", "killed" if code is not None and code < 0 else "unknown"),
            "error": st.get("error"),
            "link": st.get("link"),
        }
        if st.get("status") == "failed":
            failures.append((float(st["ended"]), role, str(st.get("error"))))
        elif code not in (None, 0) and not stopped and st.get("status") != "aborted":
            sig = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
            failures.append((t_dead, role, f"the {role} process {sig} without a report"))
    if stopped_by is None and not failures:
        return None
    failures.sort(key=lambda f: (math.isnan(f[0]), f[0]))
    first = failures[0] if failures else None
    return {
        "status": "crashed" if first is not None else "timed out",
        "first": None if first is None else first[1],
        "error": (f"the run did not finish within {timeout} s" if first is None else first[2]),
        "at_real": None if first is None else first[0],
        "processes": ends,
        "stderr": {r: tail for r in procs if (tail := _tail(work / f"{r}.stderr"))},
    }


def _tail(path: Path) -> str:
    try:
        return path.read_text(errors="replace").strip()[-1500:]
    except OSError:
        return ""


def _no_plant(spec: RunSpec, failure: dict[str, Any] | None) -> bytes:
    """The record of a run whose plant wrote none (or whose reports do not fit together):
    t0 alone, stopped there."""
    core = PlantCore(spec)
    core.abort("no usable record of the plant")
    if failure is not None:
        failure["no_data"] = True
    return core.report()


def _collect(
    spec: RunSpec,
    work: Path,
    failure: dict[str, Any] | None,
    *,
    options: dict[str, Any],
    roles: list[str],
) -> NetworkRun:
    """The run from the processes' reports; a failed run's from what they wrote (a report
    missing: the controller's journals, else nothing), so that its data up to the failure
    is kept and its result says how it failed."""
    from .roles.controller import controller_wall_report

    missing = [r for r in roles if r != "injector" and not (work / f"{r}.report").exists()]
    if failure is None and missing:  # every process finished, yet a report is not there
        failure = {
            "status": "crashed",
            "first": missing[0],
            "error": f"the {missing[0]} finished without its report",
            "at_real": None,
            "processes": {},
            "stderr": {},
        }
    if failure is not None:
        failure["missing_reports"] = missing
    injector = _read_json(work / "injector.report") or {}
    options = {**options, "injector": injector}
    sensor = _read_json(work / "sensor.report") or {
        "transmissions": [],
        "states": [],
        "out_of_box": [],
    }
    journal, events = work / "controller.report.journal", work / "controller.report.events"
    controller = _read_json(work / "controller.report")
    if controller is None:  # the journals of every process that ran as the controller
        try:
            controller = controller_wall_report(journal, events, math.nan, False)
        except (OSError, ValueError, KeyError, TypeError):
            controller = {"states": [], "received": []}

    channel = _read_json(work / "channel.report") or {"data": [], "ack": []}
    plant_path = work / "plant.report"
    plant = plant_path.read_bytes() if plant_path.exists() else _no_plant(spec, failure)
    try:
        result = assemble(spec, plant, sensor, controller)
    except Exception as exc:  # a failed run's partial reports need not fit together
        if failure is None:
            raise
        failure["assemble_error"] = f"{type(exc).__name__}: {exc}"
        empty: dict[str, Any] = {"transmissions": [], "states": [], "out_of_box": []}
        plant = _no_plant(spec, failure)
        result = assemble(spec, plant, empty, {"states": [], "received": []})
    plant_rec = pickle.loads(plant)
    sensor["resync_gaps"] = plant_rec.get("resync_gaps", [])
    sensor["late_jumps"] = plant_rec.get("late_jumps", [])
    sensor["plant_applied"] = plant_rec.get("applied", [])
    links = {
        r: st.get("link")
        for r in roles
        if (st := _read_json(work / f"{r}.report.status")) is not None
    }
    run = NetworkRun(result, channel, controller, sensor, {**options, "links": links}, failure)
    return dataclasses.replace(run, result=run.headline())


def _take_over(standby: subprocess.Popen[bytes], work: Path, epoch: float | None) -> None:
    """Tell the standby controller to bind the killed one's port and rejoin (on the wall
    clock with the epoch of t0, which the handshake fixed after it started)."""
    assert standby.stdin is not None
    try:
        standby.stdin.write(b"go\n" if epoch is None else f"go {epoch!r}\n".encode())
        standby.stdin.flush()
    except BrokenPipeError:
        err = (work / "controller.stderr").read_text(errors="replace").strip()[-1500:]
        raise NetworkError(
            f"the standby controller exited (code {standby.poll()}) before it was needed: {err}",
            parameter="restart",
        ) from None


def _dismiss(standby: subprocess.Popen[bytes]) -> None:
    """A standby controller that was not needed: end of its input, it exits."""
    assert standby.stdin is not None
    with contextlib.suppress(BrokenPipeError):
        standby.stdin.close()
    try:
        standby.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        standby.send_signal(signal.SIGKILL)
        standby.wait()


def _fault_args(faults: Faults) -> list[str]:
    return [
        "--loss",
        repr(faults.loss),
        "--duplication",
        repr(faults.duplication),
        "--reorder",
        repr(faults.reorder),
        "--reorder-delay",
        repr(faults.reorder_delay),
        "--bit-flips",
        repr(faults.bit_flip_rate),
    ]


def write_channel_log(run: NetworkRun, path: Path) -> None:
    """channel_log.csv: every frame of both directions (send time, when it started and
    left the link, bits, fate, delivery times, flipped bits)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
        w.writeheader()
        for direction in ("data", "ack"):
            for rec in run.channel[direction]:
                w.writerow({"direction": direction, **rec})


def write_network(run: NetworkRun, out: str | Path, experiment_text: str) -> Path:
    """Write the files of ``simulate --out`` plus channel_log.csv and network.json,
    atomically, into ``out`` (user files there are kept:
    :func:`bitrate_etc.export.atomic_dir`)."""
    from ..export import write_simulation

    def extra(tmp: Path) -> None:
        write_channel_log(run, tmp / "channel_log.csv")
        (tmp / "network.json").write_text(json.dumps(run.summary(), indent=1), encoding="utf-8")

    return write_simulation(run.result, out, ["csv"], experiment_text=experiment_text, extra=extra)

"""Experiment files: the TOML schema (pydantic v2), loading and dumping.

Every key is documented in ``docs/experiment-file.md``. Unknown keys are rejected with
their location and the nearest known key (``extra="forbid"``); numbers must be finite and
are strict: a string such as ``"12"`` is refused where a number is expected, and an
integer key (``pbar``) refuses 12.5.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import InvalidExperiment

__all__ = [
    "SCHEMA_VERSION",
    "ChannelSpec",
    "ControllerSpec",
    "DisturbanceSpec",
    "Experiment",
    "InitialSpec",
    "LqrSpec",
    "PerformanceSpec",
    "PlantSpec",
    "QuantizerSpec",
    "SimulationSpec",
    "dump_experiment",
    "load_experiment",
    "parse_experiment",
]

SCHEMA_VERSION = 1


def _rectangular(rows: list[list[float]]) -> list[list[float]]:
    """A matrix is a non-empty list of rows of one length."""
    if not rows or not rows[0]:
        raise ValueError("a matrix needs at least one row and one column")
    widths = sorted({len(r) for r in rows})
    if len(widths) > 1:
        raise ValueError(
            f"the rows of a matrix must have one length; got rows of {widths} entries "
            f"({len(rows)} rows)"
        )
    return rows


Matrix = Annotated[list[list[float]], AfterValidator(_rectangular)]
Vector = list[float]
PositiveFloat = Annotated[float, Field(gt=0.0)]


def _pole(value: Any) -> float | list[float]:
    """A pole of ``controller.poles``: a number (real) or a pair [re, im] (complex)."""

    def number(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool)

    if number(value):
        return float(value)
    if isinstance(value, list) and len(value) == 2 and all(number(x) for x in value):
        return [float(x) for x in value]
    raise ValueError(
        "each pole is a number (a real pole) or a pair [re, im] (a complex pole, listed with "
        f"its conjugate); got {value!r}"
    )


Pole = Annotated[float | list[float], PlainValidator(_pole)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)


class PlantSpec(_Spec):
    """``[plant]``: the matrices of (2)."""

    A: Matrix
    B: Matrix


class LqrSpec(_Spec):
    Q: Matrix
    R: Matrix


class ControllerSpec(_Spec):
    """``[controller]``: exactly one of ``K``, ``poles`` or ``lqr`` (u = K x̂, Ā = A + BK)."""

    K: Matrix | None = None
    #: real poles as numbers, complex ones as [re, im] pairs: [-1.0, [-1.5, 1.5], [-1.5, -1.5]]
    poles: list[Pole] | None = None
    lqr: LqrSpec | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> ControllerSpec:
        given = [k for k in ("K", "poles", "lqr") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of `K`, `poles` or `lqr`"
                + (f" (got {', '.join(given)})" if given else "")
            )
        return self


class PerformanceSpec(_Spec):
    """``[performance]``: Q of (6), beta and V_d of (7), a of (15a), sigma of (15b)."""

    Q: Matrix
    beta_fraction: PositiveFloat | None = None
    beta: PositiveFloat | None = None
    a: float = Field(default=1.2, gt=1.0)
    sigma: float = Field(default=0.9, gt=0.0, lt=1.0)
    V0: Literal["auto"] | Annotated[float, Field(ge=0.0)] = "auto"
    Vd0_factor: PositiveFloat | None = None
    Vd0: PositiveFloat | None = None

    @model_validator(mode="after")
    def _one_of(self) -> PerformanceSpec:
        if (self.beta_fraction is None) == (self.beta is None):
            raise ValueError("give exactly one of `beta_fraction` or `beta`")
        if self.Vd0_factor is not None and self.Vd0 is not None:
            raise ValueError("give at most one of `Vd0_factor` or `Vd0`")
        return self


class ChannelSpec(_Spec):
    """``[channel]``: pbar, T of (18), T_M of Assumption (A), and the delay model.

    Delay models: ``delay`` (a constant Delta_k in seconds, or ``"T_M"``), a
    rate-limited channel ``Delta(p) = latency + n p / rate_bps``, or a delay unknown to
    both ends, ``delay = "uniform"`` (Delta_k uniform in [0, delay_bound], seeded by
    ``simulation.seed``), ``"worst"`` (Delta_k = delay_bound) or ``"zero"`` (Delta_k = 0),
    for the timing scheme; with ``clock_tick``, both ends read reception times on a clock
    of that resolution.
    """

    pbar: int = Field(default=12, ge=1, le=52)
    T_fraction: PositiveFloat | None = None
    T: PositiveFloat | None = None
    #: "auto": a feasible T_M (the paper's rule when it is feasible); "paper": Section VI's
    #: 0.8 min{Gamma1(1,1), T, T*}; or seconds (see bitrate_etc.build.choose_T_M)
    T_M: Literal["auto", "paper"] | Annotated[float, Field(ge=0.0)] = "auto"
    delay: Literal["T_M", "uniform", "worst", "zero"] | Annotated[float, Field(ge=0.0)] = 0.0
    rate_bps: PositiveFloat | None = None
    latency: Annotated[float, Field(ge=0.0)] = 0.0
    #: bits every packet carries beside its payload on a rate-limited channel (headers)
    overhead_bits: Annotated[int, Field(ge=0)] = 0
    #: gamma of a channel of unknown delay (``delay = "uniform"`` or ``"worst"``):
    #: Delta_k in [0, delay_bound] seconds, known to neither end
    delay_bound: PositiveFloat | None = None
    #: the reception clock's resolution (s), for a channel of unknown delay: both ends read
    #: a reception time only as the first multiple t0 + k clock_tick at or after it (None:
    #: exact reception times); the design covers delay_bound + clock_tick
    clock_tick: PositiveFloat | None = None

    @model_validator(mode="after")
    def _one_of(self) -> ChannelSpec:
        if self.T_fraction is not None and self.T is not None:
            raise ValueError("give at most one of `T_fraction` or `T`")
        if self.rate_bps is not None and self.delay not in (0.0, 0):
            raise ValueError("give either `delay` or `rate_bps` (a rate-limited channel), not both")
        if self.rate_bps is None and self.latency != 0.0:
            raise ValueError("`latency` needs `rate_bps` (Delta(p) = latency + n p / rate_bps)")
        if self.rate_bps is None and self.overhead_bits:
            raise ValueError(
                "`overhead_bits` needs `rate_bps` (Delta(p) = latency + (n p + overhead_bits) / "
                "rate_bps)"
            )
        unknown = self.delay in ("uniform", "worst", "zero")
        if unknown and self.delay_bound is None:
            raise ValueError(f'`delay = "{self.delay}"` needs `delay_bound` (seconds)')
        if not unknown and self.delay_bound is not None:
            raise ValueError('`delay_bound` needs `delay = "uniform"`, `"worst"` or `"zero"`')
        if not unknown and self.clock_tick is not None:
            raise ValueError(
                "`clock_tick` (the reception clock of the timing scheme) needs `delay = "
                '"uniform"`, `"worst"` or `"zero"`'
            )
        return self


class DisturbanceSpec(_Spec):
    """``[disturbance]``: the bound nu of (3) and the signal actually applied.

    ``signal``: ``"zero"``; ``"rotating"`` (v = nu (sin wt, cos wt, 0, ...));
    ``"constant"`` (v = nu * direction / ||direction||); ``"exosystem"``
    (dw/dt = S w, v = E w, w(t0) = w0; nu must bound ||E w(t)||); ``"random"``
    (piecewise constant, uniform in the nu-ball, held for ``hold`` seconds, seeded).
    """

    nu: Annotated[float, Field(ge=0.0)] = 0.0
    signal: Literal["zero", "rotating", "constant", "exosystem", "random"] = "zero"
    omega: float = 0.5
    direction: Vector | None = None
    S: Matrix | None = None
    E: Matrix | None = None
    w0: Vector | None = None
    hold: PositiveFloat = 0.5
    seed: int | None = Field(default=None, ge=0)


class InitialSpec(_Spec):
    """``[initial]``: x(t0), x̂(t0) and d_e(t0) (the end of the zoom-out stage)."""

    x0: Vector
    xhat0: Vector | None = None
    de0_factor: PositiveFloat | None = None
    de0: PositiveFloat | None = None
    t0: float = 0.0

    @model_validator(mode="after")
    def _one_of(self) -> InitialSpec:
        if self.de0_factor is not None and self.de0 is not None:
            raise ValueError("give at most one of `de0_factor` or `de0`")
        return self


BitsSpec = Literal["minimum", "max"] | list[Annotated[int, Field(ge=1)]]


class SimulationSpec(_Spec):
    """``[simulation]``: horizon, which theorem's trigger, the bit policy, output grid."""

    horizon: float = 40.0
    #: "threshold": the coding scheme's own thresholds (``quantizer.kind = "timing"``)
    trigger: Literal["finite", "bounded", "delayed", "threshold"] = "bounded"
    bits: BitsSpec = "minimum"
    grid: int = Field(default=4000, ge=1, le=10_000_000)
    seed: int | None = Field(default=None, ge=0)
    max_transmissions: int = Field(default=100_000, ge=1)
    #: the event detector's time tolerance relative to max(1, |t|) (None: events.RTOL, 1e-12)
    event_rtol: float | None = Field(default=None, gt=0.0, le=1e-10)
    #: sampled sensing: the sensor sees x every ``sensor_period`` seconds (None: always)
    sensor_period: float | None = Field(default=None, gt=0.0)
    #: the sensor certifies the trigger negative for sensor_period + this (a lateness budget)
    sensor_lookahead: float = Field(default=0.0, ge=0.0)


class QuantizerSpec(_Spec):
    """``[quantizer]``: the coding scheme. ``"hypercube"`` is the paper's (13) (default);
    ``"modal"`` bounds the error per block of the real modal form of A
    (docs/theory/modal-quantizer.md)."""

    #: a scheme of :func:`bitrate_etc.schemes.scheme_names`, checked where the design is
    #: built (:func:`bitrate_etc.build.design_from_experiment`): the schema sits below the
    #: registry
    kind: str = "hypercube"


class Experiment(_Spec):
    """A whole experiment file."""

    title: str = ""
    schema_version: int = SCHEMA_VERSION
    plant: PlantSpec
    controller: ControllerSpec
    performance: PerformanceSpec
    channel: ChannelSpec = ChannelSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    initial: InitialSpec
    simulation: SimulationSpec = SimulationSpec()
    quantizer: QuantizerSpec = QuantizerSpec()

    @field_validator("schema_version")
    @classmethod
    def _known_version(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            raise ValueError(
                f"this bitrate-etc reads experiment files of version {SCHEMA_VERSION}; "
                f"got {v} (write `schema_version = {SCHEMA_VERSION}`, or upgrade bitrate-etc)"
            )
        return v

    def with_updates(self, updates: dict[str, Any]) -> Experiment:
        """A copy with dotted keys replaced, validated again (``{"channel.pbar": 20}``)."""
        data = self.model_dump(mode="python", exclude_none=True)
        for dotted, value in updates.items():
            parts = dotted.split(".")
            node = data
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise InvalidExperiment(
                        f"`{dotted}` is not a key of the experiment file", parameter=dotted
                    )
            node[parts[-1]] = value
        return parse_experiment(data, source="<updated experiment>")


#: parts of a pydantic error location that name a branch of a union, not a key
_UNION_TAG = re.compile(r"^(float|int|str|bool|constrained-\w+|function-\w+|.*[\[\]'(].*)$")


def _keys_at(model: type[BaseModel], path: tuple[str, ...]) -> list[str]:
    """The keys allowed in the table at ``path`` of ``model`` (``()``: the top level)."""
    for part in path:
        field = model.model_fields.get(part)
        if field is None:
            return []
        inner = [
            a
            for a in (field.annotation, *typing.get_args(field.annotation))
            if isinstance(a, type) and issubclass(a, BaseModel)
        ]
        if not inner:
            return []
        model = inner[0]
    return list(model.model_fields)


def _unknown_key(loc: tuple[Any, ...], root: type[BaseModel]) -> str:
    """`a.b` is not a key: the nearest key, or the keys of its table."""
    path = tuple(str(p) for p in loc)
    where = ".".join(path)
    keys = _keys_at(root, path[:-1])
    near = difflib.get_close_matches(path[-1], keys, n=1, cutoff=0.6)
    prefix = ".".join(path[:-1])
    table = f"[{prefix}]" if prefix else "the top level"
    if near:
        return f"unknown key `{where}` (did you mean `{'.'.join((*path[:-1], near[0]))}`?)"
    if keys:
        return f"unknown key `{where}` (the keys of {table}: {', '.join(keys)})"
    return f"unknown key `{where}`"


def format_validation_error(
    exc: ValidationError, source: str, root: type[BaseModel] | None = None
) -> InvalidExperiment:
    errors = exc.errors()
    first = errors[0]

    def clean(loc: tuple[Any, ...]) -> tuple[Any, ...]:
        return tuple(p for p in loc if isinstance(p, int) or not _UNION_TAG.match(str(p)))

    key = clean(first["loc"])
    same = [e for e in errors if clean(e["loc"]) == key]  # the branches of one union
    loc = ".".join(f"[{p}]" if isinstance(p, int) else str(p) for p in key).replace(".[", "[")
    kind = first["type"]
    if kind == "extra_forbidden":
        msg = f"{source}: {_unknown_key(key, root or Experiment)}"
    elif kind == "missing":
        msg = f"{source}: missing required key `{loc}`"
    elif kind in ("finite_number",):
        msg = f"{source}: `{loc}` must be a finite number; got {first.get('input')!r}"
    else:
        texts = []
        for e in same:
            text = e["msg"]
            if text.startswith("Value error, "):
                text = text[len("Value error, ") :]
            if e["type"] in ("float_type", "int_type") and isinstance(e.get("input"), str):
                text += " (write it without quotes)"
            if text not in texts:
                texts.append(text)
        where = f"`{loc}`" if loc else "the experiment"
        msg = f"{source}: {where}: {'; or: '.join(texts)}"
        if (
            "input" in first
            and kind not in ("value_error",)
            and not isinstance(first["input"], dict)
        ):
            msg += f" (got {first['input']!r})"
    extra = len(errors) - len(same)
    if extra > 0:
        msg += f" (and {extra} more problem{'s' if extra > 1 else ''})"
    return InvalidExperiment(msg, parameter=loc or None)


def _reject_nonfinite(obj: Any, source: str, path: str = "") -> None:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise InvalidExperiment(
            f"{source}: `{path}` must be a finite number; got {obj!r}", parameter=path
        )
    if isinstance(obj, dict):
        for k, v in obj.items():
            _reject_nonfinite(v, source, f"{path}.{k}" if path else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _reject_nonfinite(v, source, f"{path}[{i}]")


def parse_experiment(data: dict[str, Any], *, source: str = "<experiment>") -> Experiment:
    """Validate a mapping (e.g. parsed TOML) into an :class:`Experiment`."""
    _reject_nonfinite(data, source)
    try:
        return Experiment.model_validate(data)
    except ValidationError as exc:
        raise format_validation_error(exc, source) from exc


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file (TOML). ``"-"`` reads standard input."""
    import sys

    if str(path) == "-":
        text, source = sys.stdin.read(), "<stdin>"
    else:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError as exc:
            raise InvalidExperiment(f"{p}: no such file", parameter="path") from exc
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidExperiment(f"{p}: cannot be read: {exc}", parameter="path") from exc
        source = str(p)
    return loads_experiment(text, source=source)


def loads_experiment(text: str, *, source: str = "<string>") -> Experiment:
    """Parse and validate experiment TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InvalidExperiment(f"{source}: not valid TOML: {exc}", parameter="file") from exc
    return parse_experiment(data, source=source)


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_experiment(exp: Experiment) -> str:
    """Write an experiment as TOML text (floats in shortest round-trip form)."""
    data = exp.model_dump(mode="python", exclude_none=True)
    lines: list[str] = []
    for key in ("title", "schema_version"):
        if key in data:
            lines.append(f"{key} = {toml_value(data.pop(key))}")
    for section, body in data.items():
        lines.append("")
        lines.append(f"[{section}]")
        for k, v in body.items():
            lines.append(f"{k} = {toml_value(v)}")
    return "\n".join(lines) + "\n"

"""Campaign files: the schema, its validation, and the cases it expands to (docs/campaigns.md).

A campaign is a base scenario, the methods to compare (controller x observer) and axes to vary,
each by a dotted path into the scenario schema (``faults[0].schedule[0][1]``, ``plant.mass``,
``initial_state.position``): a grid (``values``) or draws from a distribution (``uniform``,
``normal``, ``choice``), or both. The cases are every method x every grid point x every draw,
in that order; each is a scenario mapping validated as a scenario file is. Every error is a
:class:`ConfigError` naming the field (``axes.onset.uniform: ...``).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..compare import METHODS, method_raw
from ..core import config as cfg
from ..core.config import ConfigError
from ..core.controllers import CONTROLLERS
from ..core.scenario import OBSERVERS, TOP_KEYS, Scenario, parse_scenario
from ..paths import scenario_path

CAMPAIGN_KEYS = ("name", "description", "scenario", "overrides", "methods", "axes", "samples",
                 "sample_seed", "report")
AXIS_KEYS = ("path", "paths", "values", "uniform", "normal", "choice", "relative")
DISTRIBUTIONS = ("uniform", "normal", "choice")
#: the methods a campaign compares when it names none: the paper's method and two baselines
DEFAULT_METHODS = (("anftsm", "adaptive"), ("smc", "adaptive"), ("pid", "none"))
#: the most cases one campaign may hold
MAX_CASES = 1_000_000
#: columns of the results table an axis may not be named after
RESERVED = ("case", "point", "method", "status", "success", "scenario", "outcome")
#: columns an axis may be named after only when it sets what they report
SAME_AS = {"seed": "seed", "controller": "controller.type", "observer": "observer.type",
           "plant": "plant.model"}

_STEP = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


@dataclass(frozen=True)
class Method:
    """One method a campaign compares: its label in tables and figures, and what it runs."""

    label: str
    controller: str
    observer: str


@dataclass(frozen=True)
class Axis:
    """One varied quantity: its name (a column of the results), the scenario paths it sets,
    and either grid ``values`` or a ``distribution`` (name, parameters) drawn ``samples``
    times; ``relative``: the value is added to the base scenario's value at each path."""

    name: str
    paths: tuple[str, ...]
    values: tuple[Any, ...] | None = None
    distribution: tuple[str, Any] | None = None
    relative: bool = False

    @property
    def random(self) -> bool:
        return self.distribution is not None


@dataclass(frozen=True)
class Case:
    """One run of a campaign: its index, its point (the same for every method), the method
    and the axis values, and the scenario mapping it runs."""

    index: int
    point: int
    method: Method
    values: dict[str, Any]
    raw: dict[str, Any]

    def scenario(self) -> Scenario:
        return parse_scenario(self.raw)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (docs/campaigns.md)."""

    name: str
    description: str
    base: dict[str, Any]             # the base scenario mapping, overrides applied
    methods: tuple[Method, ...]
    axes: tuple[Axis, ...]
    samples: int                     # draws of the random axes (0: none)
    sample_seed: int
    envelope: tuple[str, str] | None  # the two axes of the report's envelope figure
    spec: dict[str, Any]             # what the file said, base scenario included (provenance)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.random)

    @property
    def random_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.random)

    @property
    def points(self) -> int:
        """Grid points x draws: the cases of one method."""
        return math.prod(len(a.values) for a in self.grid_axes) * max(self.samples, 1)

    def __len__(self) -> int:
        return len(self.methods) * self.points

    @property
    def fingerprint(self) -> str:
        """A hash of everything that decides the cases: the same for the same campaign."""
        text = json.dumps(self.spec, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def draws(self) -> dict[str, list[Any]]:
        """Each random axis's ``samples`` draws, in order (docs/campaigns.md, "Sampling"):
        axis ``name`` draws from ``numpy.random.default_rng([sample_seed, crc32(name)])``, so
        an axis's draws depend on the seed and its name only."""
        out = {}
        for axis in self.random_axes:
            rng = np.random.default_rng([self.sample_seed, zlib.crc32(axis.name.encode())])
            kind, params = axis.distribution
            if kind == "uniform":
                low, high = params
                draws = rng.uniform(low, high, size=(self.samples, *np.shape(low)))
            elif kind == "normal":
                mean, std = params
                draws = rng.normal(mean, std, size=(self.samples, *np.shape(mean)))
            else:
                draws = [params[i] for i in rng.integers(len(params), size=self.samples)]
            out[axis.name] = [_plain(d) for d in draws]
        return out

    def cases(self) -> list[Case]:
        """Every case: methods outermost, then the grid (the first axis slowest), then the
        draws; case ``i`` of method ``m`` at point ``p`` has ``i = m * points + p``. Made once
        (the validation, the tasks and the report share them)."""
        return self._cases

    @functools.cached_property
    def _cases(self) -> list[Case]:
        grid = self.grid_axes
        draws = self.draws()
        n_draws = max(self.samples, 1)
        out = []
        for m, method in enumerate(self.methods):
            start = method_raw(self.base, method.controller, method.observer)
            for g, values in enumerate(itertools.product(*(a.values for a in grid))):
                for d in range(n_draws):
                    chosen = dict(zip((a.name for a in grid), values))
                    chosen.update({name: v[d] for name, v in draws.items()})
                    point = g * n_draws + d
                    out.append(Case(m * self.points + point, point, method, chosen,
                                    self._apply(start, chosen)))
        return out

    @functools.cached_property
    def scenarios(self) -> list[Scenario]:
        """Every case's scenario, parsed once (in case order); a case that is not a valid
        scenario is an error naming the campaign's field, the case and its values."""
        out = []
        for case in self.cases():
            try:
                out.append(parse_scenario(case.raw))
            except ConfigError as exc:
                values = ", ".join(f"{k}={_short(v)}" for k, v in case.values.items())
                raise ConfigError(_blame(self, exc.field), f"case {case.index} "
                                  f"({case.method.label}; {values}) is not a valid scenario: "
                                  f"{exc}") from None
        return out

    def _apply(self, raw: dict[str, Any], chosen: dict[str, Any]) -> dict[str, Any]:
        raw = copy.deepcopy(raw)
        for axis in self.axes:
            for path in axis.paths:
                value = chosen[axis.name]
                if axis.relative:
                    value = _plain(np.add(get_path(self.base, path, axis.name), value))
                try:
                    set_path(raw, path, value)
                except ConfigError as exc:
                    raise ConfigError(f"axes.{axis.name}", str(exc)) from None
        return raw


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file; its ``scenario`` is a path relative to the file (or
    a shipped scenario's name)."""
    path = Path(path)
    raw = cfg.read_yaml(path, "campaign file")
    if not isinstance(raw, dict):
        raise ConfigError("", f"{path} must hold a mapping of campaign fields")
    return parse_campaign(raw, path.parent)


def parse_campaign(raw: dict[str, Any], folder: Path | None = None) -> Campaign:
    """Validate a campaign mapping (docs/campaigns.md); ``folder``: where its scenario path is
    relative to. Every case is validated as a scenario before this returns."""
    cfg.mapping(raw, "", CAMPAIGN_KEYS, required=("scenario", "axes"))
    base = _base(raw["scenario"], folder)
    for key, value in cfg.mapping(raw.get("overrides"), "overrides").items():
        _check_path(str(key), f"overrides.{key}")
        try:
            set_path(base, str(key), _plain(value))
        except ConfigError as exc:
            raise ConfigError(f"overrides.{key}", str(exc)) from None
    methods = _methods(raw.get("methods"))
    axes = _axes(raw["axes"], base)
    random = [a for a in axes if a.random]
    samples = cfg.integer(raw.get("samples", 0), "samples", low=0)
    if random and not samples:
        raise ConfigError("samples", f"is required (> 0): axis {random[0].name!r} draws from a "
                          "distribution; say how many draws")
    if samples and not random:
        raise ConfigError("samples", "no axis draws from a distribution (uniform, normal, "
                          "choice); drop samples or give an axis one")
    sample_seed = cfg.integer(raw.get("sample_seed", 0), "sample_seed", low=0)
    report = cfg.mapping(raw.get("report"), "report", ("envelope",))
    envelope = None
    if "envelope" in report:
        names = cfg.sequence(report["envelope"], "report.envelope")
        if len(names) != 2 or any(n not in {a.name for a in axes} for n in names):
            raise ConfigError("report.envelope", "must name two of the axes "
                              f"({', '.join(a.name for a in axes)}), got {names!r}")
        envelope = (str(names[0]), str(names[1]))
    spec = {"name": str(raw.get("name", "campaign")), "base": base,
            "methods": [vars(m) for m in methods], "axes": [vars(a) for a in axes],
            "samples": samples, "sample_seed": sample_seed}
    campaign = Campaign(name=spec["name"], description=str(raw.get("description", "")),
                        base=base, methods=methods, axes=axes, samples=samples,
                        sample_seed=sample_seed, envelope=envelope, spec=spec)
    if len(campaign) > MAX_CASES:
        raise ConfigError("axes", f"the campaign has {len(campaign):,} cases, more than the "
                          f"{MAX_CASES:,} one campaign may hold; split it or draw fewer samples")
    _validate_cases(campaign)
    return campaign


def _base(value: Any, folder: Path | None) -> dict[str, Any]:
    if isinstance(value, Mapping):
        base = dict(value)
    elif isinstance(value, str):
        given = Path(value)
        path = given if given.is_absolute() or folder is None else folder / given
        if not path.is_file():
            path = scenario_path(value)
        if not path.is_file():
            raise ConfigError("scenario", f"scenario file {value} does not exist (relative to the "
                              "campaign file, or a shipped scenario's name)")
        base = cfg.read_yaml(path, "scenario file")
        if not isinstance(base, dict):
            raise ConfigError("scenario", f"{path} must hold a mapping of scenario fields")
    else:
        raise ConfigError("scenario", "must be a scenario file's path or a scenario mapping, got "
                          f"{type(value).__name__}")
    try:
        parse_scenario(base)
    except ConfigError as exc:
        raise ConfigError("scenario", f"the base scenario is not valid: {exc}") from None
    return copy.deepcopy(base)


def _methods(value: Any) -> tuple[Method, ...]:
    if value is None:
        return tuple(Method(_label(c, o), c, o) for c, o in DEFAULT_METHODS)
    items = cfg.sequence(value, "methods")
    if not items:
        raise ConfigError("methods", "must hold at least one method")
    out = []
    for i, item in enumerate(items):
        path = cfg.join("methods", i)
        m = cfg.mapping(item, path, ("label", "controller", "observer"), required=("controller",))
        c = cfg.choice(m["controller"], cfg.join(path, "controller"), CONTROLLERS)
        o = cfg.choice(m.get("observer", "none"), cfg.join(path, "observer"), OBSERVERS)
        out.append(Method(str(m.get("label", _label(c, o))), c, o))
    labels = [m.label for m in out]
    for i, label in enumerate(labels):
        if labels.index(label) != i:
            raise ConfigError(cfg.join("methods", i), f"method {label!r} is listed twice")
    return tuple(out)


def _label(controller: str, observer: str) -> str:
    for label, pair in METHODS.items():
        if pair == (controller, observer):
            return label
    return f"{controller} + {observer} observer"


def _axes(value: Any, base: dict[str, Any]) -> tuple[Axis, ...]:
    items = cfg.mapping(value, "axes")
    if not items:
        raise ConfigError("axes", "must hold at least one axis (a name with a path and values "
                          "or a distribution)")
    out = []
    for name, item in items.items():
        name = str(name)
        where = f"axes.{name}"
        if name in RESERVED:
            raise ConfigError(where, f"{name!r} is a column of the results table; name the axis "
                              "otherwise")
        a = cfg.mapping(item, where, AXIS_KEYS)
        if name in SAME_AS and [a.get("path")] != [SAME_AS[name]]:
            raise ConfigError(where, f"{name!r} is a column of the results table (the run's "
                              f"{SAME_AS[name]}); an axis of that name must set path "
                              f"{SAME_AS[name]}, or name the axis otherwise")
        if ("path" in a) == ("paths" in a):
            raise ConfigError(where, "give path (one scenario field) or paths (several set "
                              "together), not both and not neither")
        paths = [a["path"]] if "path" in a else cfg.sequence(a["paths"], f"{where}.paths")
        if not paths:
            raise ConfigError(f"{where}.paths", "must name at least one scenario field")
        for i, p in enumerate(paths):
            at = f"{where}.path" if "path" in a else f"{where}.paths[{i}]"
            if not isinstance(p, str):
                raise ConfigError(at, f"must be a dotted path (faults[0].schedule[0][1]), got "
                                  f"{type(p).__name__} {p!r}")
            _check_path(p, at)
        for other in out:
            shared = sorted(set(paths) & set(other.paths))
            if shared:
                raise ConfigError(where, f"sets {shared[0]}, which axis {other.name!r} sets too; "
                                  "give each field one axis (or one axis several paths)")
        relative = cfg.boolean(a.get("relative", False), f"{where}.relative")
        kinds = [k for k in ("values", *DISTRIBUTIONS) if k in a]
        if len(kinds) != 1:
            raise ConfigError(where, "give exactly one of values (a grid), uniform, normal or "
                              f"choice; got {', '.join(kinds) or 'none'}")
        kind = kinds[0]
        at = f"{where}.{kind}"
        if kind == "values":
            values = cfg.sequence(a["values"], at)
            if not values:
                raise ConfigError(at, "must hold at least one value")
            axis = Axis(name, tuple(paths), values=tuple(_plain(v) for v in values),
                        relative=relative)
        else:
            axis = Axis(name, tuple(paths), distribution=(kind, _distribution(kind, a[kind], at)),
                        relative=relative)
        if relative:
            if kind == "choice":
                raise ConfigError(f"{where}.relative", "a choice cannot be relative")
            for p in paths:
                get_path(base, p, name, f"{where}.relative")
        out.append(axis)
    return tuple(out)


def _distribution(kind: str, value: Any, at: str) -> Any:
    if kind == "choice":
        options = cfg.sequence(value, at)
        if not options:
            raise ConfigError(at, "must hold at least one option")
        return tuple(_plain(o) for o in options)
    if kind == "uniform":
        pair = cfg.sequence(value, at)
        if len(pair) != 2:
            raise ConfigError(at, f"must be [low, high], got {value!r}")
        low, high = (_numbers(v, f"{at}[{i}]") for i, v in enumerate(pair))
        if np.shape(low) != np.shape(high):
            raise ConfigError(at, "low and high must have the same length")
        if np.any(np.asarray(high) < np.asarray(low)):
            raise ConfigError(at, f"high must be >= low, got {value!r}")
        return low, high
    n = cfg.mapping(value, at, ("mean", "std"), required=("mean", "std"))
    mean, std = _numbers(n["mean"], f"{at}.mean"), _numbers(n["std"], f"{at}.std")
    if np.shape(std) not in ((), np.shape(mean)):
        raise ConfigError(f"{at}.std", "must be a number or as long as mean")
    if np.any(np.asarray(std) < 0):
        raise ConfigError(f"{at}.std", f"must be >= 0, got {n['std']!r}")
    return mean, std


def _numbers(value: Any, at: str) -> Any:
    """A number or a list of numbers (a vector axis)."""
    if isinstance(value, (list, tuple)):
        return tuple(cfg.vector(value, at, len(value)).tolist())
    return cfg.number(value, at)


def _validate_cases(campaign: Campaign) -> None:
    """Every case must be a valid scenario: the first error names the case, its values and
    the field. A random axis's whole range must be too (each option of a choice, both ends of
    a uniform), whether drawn or not, so another seed cannot make a valid file invalid."""
    if not campaign.scenarios:  # parses (and keeps) every case's scenario
        return
    first = campaign.cases()[0]
    start = method_raw(campaign.base, first.method.controller, first.method.observer)
    for axis in campaign.random_axes:
        kind, params = axis.distribution
        ends = params if kind in ("choice", "uniform") else ()
        for value in ends:
            try:
                parse_scenario(campaign._apply(start, {**first.values,
                                                       axis.name: _plain(value)}))
            except ConfigError as exc:
                raise ConfigError(f"axes.{axis.name}.{kind}", f"{_short(_plain(value))} is not "
                                  f"valid in this scenario: {exc}") from None


def _blame(campaign: Campaign, field: str) -> str:
    """The campaign field behind a scenario field's error: the axis that sets it, else the
    base scenario."""
    for axis in campaign.axes:
        if any(field == p or field.startswith(p + ".") or field.startswith(p + "[")
               for p in axis.paths):
            return f"axes.{axis.name}"
    return "scenario"


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return str(value)


def _plain(value: Any) -> Any:
    """numpy numbers and arrays as Python numbers and lists (what YAML writes)."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def parse_path(path: str) -> list[str | int]:
    """``faults[0].schedule[0][1]`` as ``["faults", 0, "schedule", 0, 1]``."""
    steps: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _STEP.match(path, pos)
        if m is None or (pos == 0 and m.group(0).startswith(".")):
            raise ConfigError("", f"{path!r} is not a dotted path (like faults[0].schedule[0][1] "
                              f"or plant.mass): cannot read {path[pos:]!r}")
        steps.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if not steps:
        raise ConfigError("", "an empty path")
    return steps


def _check_path(path: str, at: str) -> None:
    try:
        steps = parse_path(path)
    except ConfigError as exc:
        raise ConfigError(at, str(exc)) from None
    if steps[0] not in TOP_KEYS:
        raise ConfigError(at, f"{path!r} does not start with a scenario field; expected one of: "
                          f"{', '.join(TOP_KEYS)}")


def get_path(raw: Any, path: str, axis: str = "", at: str | None = None) -> Any:
    """The value at ``path`` in the scenario mapping ``raw``."""
    node = raw
    for step in parse_path(path):
        ok = (isinstance(node, Mapping) and step in node if isinstance(step, str)
              else isinstance(node, Sequence) and not isinstance(node, str) and step < len(node))
        if not ok:
            raise ConfigError(at or f"axes.{axis}", f"the base scenario has no {path}: a relative "
                              "axis adds to the value there")
        node = node[step]
    return node


def set_path(raw: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` in the scenario mapping ``raw`` to ``value``; missing mappings on the way
    are made (``nominal.mass`` on a scenario without ``nominal``), list items must exist. A
    section given by its type alone (``controller: pid``) becomes ``{type: pid}``."""
    steps = parse_path(path)
    node: Any = raw
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        where = _render(steps[:i + 1])
        if isinstance(step, str):
            if isinstance(node, Mapping):
                if last:
                    node[step] = value
                    return
                child = node.get(step)
                if child is None:
                    child = node[step] = {}
                elif isinstance(child, str) and step in ("controller", "observer", "noise"):
                    child = node[step] = {"type": child}
                node = child
            else:
                raise ConfigError("", f"{where}: {_render(steps[:i])} is not a mapping in the "
                                  "base scenario")
        else:
            if not isinstance(node, list) or step >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ConfigError("", f"{where}: the base scenario's {_render(steps[:i])} has "
                                  f"{size} items")
            if last:
                node[step] = value
                return
            node = node[step]


def _render(steps: Sequence[str | int]) -> str:
    out = ""
    for s in steps:
        out = cfg.join(out, s)
    return out


def campaign_from_spec(spec: Mapping[str, Any], description: str = "",
                       envelope: Sequence[str] | None = None) -> Campaign:
    """The campaign a directory's manifest describes (its ``spec``, as
    :attr:`Campaign.spec` wrote it): the report rebuilds the cases from it."""
    axes = tuple(Axis(a["name"], tuple(a["paths"]),
                      values=None if a["values"] is None else tuple(a["values"]),
                      distribution=None if a["distribution"] is None
                      else (a["distribution"][0], _restore(a["distribution"][1])),
                      relative=a["relative"]) for a in spec["axes"])
    return Campaign(name=spec["name"], description=description, base=spec["base"],
                    methods=tuple(Method(**m) for m in spec["methods"]), axes=axes,
                    samples=spec["samples"], sample_seed=spec["sample_seed"],
                    envelope=tuple(envelope) if envelope else None, spec=dict(spec))


def _restore(params: Any) -> Any:
    """Distribution parameters as :func:`_distribution` made them (tuples, not JSON lists)."""
    if isinstance(params, list):
        return tuple(_restore(p) for p in params)
    return params

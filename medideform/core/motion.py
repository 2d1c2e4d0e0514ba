"""The motion protocol: parameter descriptions and the checked wrapper around a motion plugin.

A motion plugin is a plain module (see ``plugins/README.md``) that declares ``NAME``, ``TITLE``,
``DESCRIPTION``, ``PARAMETERS``, ``PERIOD`` (or ``period(params)``) and gives
``positions(rest_controls, is_hull, t, params)``. :class:`Motion` wraps such a module: it fills
defaults and checks ranges, checks every output for shape and finiteness, and pins the hull
controls to their rest positions, so a plugin cannot break the loop or the enclosing hull.

Also here: small numpy helpers that plugin authors may use (principal frame, smooth pulses).
Nothing in this module imports Qt, VTK or pyvista.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from medideform.core.constants import (
    MOTION_TIME_LIMIT_ENV,
    MOTION_TIME_LIMIT_S,
    SUGGEST_TIME_LIMIT_S,
)
from medideform.core.errors import MedideformError, MotionParameterError
from medideform.core.inputs import MAX_JSON_BYTES, read_text_limited
from medideform.core.timelimit import TimeLimitExceeded, time_limit

#: The kinds of parameter a plugin may declare.
PARAMETER_KINDS = ("float", "int", "bool", "choice", "json")
#: Names a motion may take: lower-case identifiers (they are typed on the command line).
NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")
#: Range of the amplitude factor every motion takes (1 = the physiological default).
AMPLITUDE_RANGE = (0.0, 2.0)
#: Longest rendering of a rejected value in an error message.
MAX_SHOWN = 80
#: Strings accepted as booleans (command-line ``--set key=value``).
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


class MotionContractError(MedideformError, ValueError):
    """A motion plugin broke the contract (bad declaration, wrong output, or it raised)."""


class MotionTimeoutError(MotionContractError):
    """A motion plugin ran longer than its time limit (``time_limit_s``) and was stopped."""


def time_limit_s(what: str = "positions") -> float:
    """Seconds a plugin function may run: ``MOTION_TIME_LIMIT_S`` (``SUGGEST_TIME_LIMIT_S`` for
    ``suggest_controls``, which sees the whole mesh); ``MEDIDEFORM_MOTION_TIMEOUT_S`` overrides
    both.
    """
    env = os.environ.get(MOTION_TIME_LIMIT_ENV, "").strip()
    if env:
        try:
            value = float(env)
        except ValueError:
            value = math.nan
        if math.isfinite(value) and value > 0:
            return value
    return SUGGEST_TIME_LIMIT_S if what == "suggest_controls" else MOTION_TIME_LIMIT_S


@dataclass(frozen=True)
class Parameter:
    """One parameter of a motion: its default, its allowed range and how to show it.

    Attributes
    ----------
    name : str
        Identifier used in ``params`` dicts and on the command line (``--set name=value``).
    default : float, int, str, bool or JSON value
        Value used when the caller gives none; must itself be valid.
    minimum, maximum : float or None
        Inclusive bounds of ``float`` and ``int`` parameters (None = unbounded).
    unit : str
        Unit shown to the user (``"bpm"``, ``"deg"``, ``"s"``; empty for a plain fraction).
    help : str
        One sentence a clinician understands.
    kind : str
        One of ``PARAMETER_KINDS``.
    choices : tuple of str
        The allowed values of a ``choice`` parameter.
    """

    name: str
    default: Any = field(hash=False)  # a json default is a list, which cannot be hashed
    minimum: float | None = None
    maximum: float | None = None
    unit: str = ""
    help: str = ""
    kind: str = "float"
    choices: tuple = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise MotionContractError(
                f"parameter name {self.name!r} is not a lower-case identifier"
            )
        if self.kind not in PARAMETER_KINDS:
            raise MotionContractError(
                f"parameter {self.name!r}: kind {self.kind!r} is not one of "
                f"{', '.join(PARAMETER_KINDS)}"
            )
        object.__setattr__(self, "choices", tuple(self.choices))
        if self.kind == "choice" and not self.choices:
            raise MotionContractError(f"parameter {self.name!r}: a choice parameter needs choices")
        if (
            self.minimum is not None
            and self.maximum is not None
            and float(self.minimum) > float(self.maximum)
        ):
            raise MotionContractError(f"parameter {self.name!r}: minimum exceeds maximum")
        try:
            self.coerce(self.default, motion="")
        except MotionParameterError as exc:
            raise MotionContractError(
                f"parameter {self.name!r}: its default is invalid ({exc})"
            ) from exc

    @classmethod
    def from_spec(cls, spec: Parameter | Mapping[str, Any]) -> Parameter:
        """A :class:`Parameter` from itself or from a plain dict with the same field names."""
        if isinstance(spec, Parameter):
            return spec
        if isinstance(spec, Mapping):
            try:
                return cls(**dict(spec))
            except TypeError as exc:
                raise MotionContractError(f"parameter {dict(spec).get('name')!r}: {exc}") from exc
        raise MotionContractError(
            f"a parameter must be a Parameter or a dict, got {type(spec).__name__}"
        )

    def range_text(self) -> str:
        """The allowed values, as shown in error messages and in ``medideform motions``."""
        if self.kind == "bool":
            return "true/false"
        if self.kind == "choice":
            return "|".join(str(c) for c in self.choices)
        if self.kind == "json":
            return "JSON or a .json file"
        lo = "-inf" if self.minimum is None else _fmt(self.minimum)
        hi = "inf" if self.maximum is None else _fmt(self.maximum)
        return f"{lo}..{hi}"

    def coerce(self, value: Any, motion: str = "") -> Any:
        """``value`` converted to this parameter's kind and checked against its range.

        Strings are parsed (the command line passes ``--set key=value`` as text); a ``json``
        string that does not start like JSON is read as the path of a ``.json`` file.

        Raises
        ------
        MotionParameterError
            One line naming the parameter, the value and what is allowed.
        """
        where = f"parameter '{self.name}'" + (f" of motion '{motion}'" if motion else "")
        allowed = f"allowed: {self.range_text()}" + (f" {self.unit}" if self.unit else "")

        def bad(why: str = "") -> MotionParameterError:
            detail = f" ({why})" if why else ""
            shown = repr(value)
            if len(shown) > MAX_SHOWN:  # a keyframe list can be megabytes: show its start
                shown = shown[: MAX_SHOWN - 3] + "..."
            return MotionParameterError(f"{where} got {shown}{detail}; {allowed}")

        if self.kind == "json":
            return _coerce_json(value, bad)
        if self.kind == "choice":
            text = str(value).strip() if isinstance(value, str) else value
            if text not in self.choices:
                raise bad()
            return text
        if self.kind == "bool":
            if isinstance(value, bool | np.bool_):
                return bool(value)
            if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
                return value.strip().lower() in _TRUE
            if isinstance(value, int | np.integer) and value in (0, 1):
                return bool(value)
            raise bad()
        if isinstance(value, bool | np.bool_):
            raise bad("a number is needed")
        try:
            number = float(value.strip()) if isinstance(value, str) else float(value)
        except OverflowError:  # a JSON integer of hundreds of digits
            raise bad("not finite") from None
        except (TypeError, ValueError):
            raise bad("a number is needed") from None
        if not math.isfinite(number):
            raise bad("not finite")
        if self.kind == "int":
            if number != round(number):
                raise bad("a whole number is needed")
            number = int(round(number))
        if (self.minimum is not None and number < self.minimum) or (
            self.maximum is not None and number > self.maximum
        ):
            raise bad("out of range")
        return number


def _coerce_json(value: Any, bad: Callable[[str], MotionParameterError]) -> Any:
    if not isinstance(value, str):
        try:
            json.dumps(value)
        except (TypeError, ValueError):
            raise bad("not JSON-serializable") from None
        return copy.deepcopy(value)
    text = value.strip()
    if text[:1] in "[{" or text in ("null", "true", "false") or re.match(r"^-?\d", text):
        source = text
    else:
        path = Path(text).expanduser()
        try:  # a regular file of bounded size only: a FIFO or /dev/zero would hang or fill memory
            source = read_text_limited(path, "file", MAX_JSON_BYTES)
        except MedideformError as exc:
            raise bad(f"cannot read it: {exc}") from None
    try:
        return json.loads(source)
    except json.JSONDecodeError as exc:
        raise bad(f"invalid JSON at line {exc.lineno} column {exc.colno}") from None


def _fmt(x: float) -> str:
    return f"{x:g}"


#: Added to every motion that does not declare its own ``amplitude``.
AMPLITUDE = Parameter(
    "amplitude",
    1.0,
    *AMPLITUDE_RANGE,
    unit="",
    help="Scale of the motion for teaching: 0 = rest, 1 = physiological default, 2 = doubled.",
)


@dataclass(frozen=True)
class EjectionSpec:
    """A motion's ejection-fraction hook (``EJECTION = (fraction_parameter, basis_parameter)``).

    The motion asks for an ejection fraction (a float parameter) and says with a choice parameter
    (``"mesh"`` or ``"controls"``) whether the MESH must eject it; the program then solves for
    the controls' value that does (:mod:`medideform.ejection`).

    Attributes
    ----------
    fraction, basis : str
        Names of the fraction parameter and of the basis parameter.
    low, high : float
        Declared range of the fraction parameter (0..0.9 where it declares no bound).
    """

    fraction: str
    basis: str
    low: float = 0.0
    high: float = 0.9

    @classmethod
    def declared(cls, ejection: Any, parameters: Sequence[Parameter]) -> EjectionSpec:
        """The checked hook of a plugin's ``EJECTION`` among its declared ``parameters``.

        Raises
        ------
        MotionContractError
            It does not name a float fraction and a ``mesh``/``controls`` choice parameter.
        """
        by_name = {p.name: p for p in parameters}
        try:
            fraction, basis = (str(x) for x in ejection)
            f, b = by_name[fraction], by_name[basis]
        except (TypeError, ValueError, KeyError):
            raise MotionContractError(
                "EJECTION must name two declared parameters: (fraction, basis)"
            ) from None
        if f.kind != "float" or b.kind != "choice" or not {"mesh", "controls"} <= set(b.choices):
            raise MotionContractError(
                "EJECTION: the fraction must be a float parameter and the basis a choice "
                "of 'mesh' and 'controls'"
            )
        low = float(f.minimum) if f.minimum is not None else 0.0
        high = float(f.maximum) if f.maximum is not None else 0.9
        return cls(fraction, basis, low, high)

    def asked(self, params: Mapping[str, Any]) -> float:
        """The ejection fraction (0..1) validated ``params`` ask for."""
        return float(params[self.fraction])

    def on_mesh(self, params: Mapping[str, Any]) -> bool:
        """True when ``params`` ask the MESH to eject the fraction (basis ``"mesh"``)."""
        return params[self.basis] == "mesh"

    def with_controls(self, params: Mapping[str, Any], value: float) -> dict[str, Any]:
        """``params`` that make the controls eject ``value`` (basis ``"controls"``)."""
        return {**params, self.fraction: float(value), self.basis: "controls"}


#: The plugin functions a motion may give besides ``positions`` (keyword = module attribute).
_OPTIONAL_FUNCTIONS = ("suggest_controls", "check_params", "own_controls", "record")


def check_declaration(
    name: Any,
    title: Any,
    description: Any,
    period: Any,
    parameters: Any,
    functions: Mapping[str, Any],
) -> list[Parameter]:
    """Check a plugin's declarations and return its parameters (``amplitude`` not yet added).

    Parameters
    ----------
    name, title, description, period, parameters
        The plugin's ``NAME``, ``TITLE``, ``DESCRIPTION``, ``PERIOD`` (or ``period``) and
        ``PARAMETERS``.
    functions : mapping of str to callable or None
        ``positions`` and the optional functions, by name; None = not given.

    Raises
    ------
    MotionContractError
        One line naming the first declaration that is wrong.
    """
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise MotionContractError(f"NAME {name!r} is not a lower-case identifier")
    for label, text in (("TITLE", title), ("DESCRIPTION", description)):
        if not isinstance(text, str) or not text.strip():
            raise MotionContractError(f"{label} must be a non-empty string")
    for what, func in functions.items():
        if (func is not None or what == "positions") and not callable(func):
            raise MotionContractError(f"{what} is not a function")
    if not callable(period):
        try:
            value = float(period)
        except (TypeError, ValueError):
            raise MotionContractError(
                "PERIOD must be a number of seconds or period(params)"
            ) from None
        if not (math.isfinite(value) and value > 0):
            raise MotionContractError(f"PERIOD must be positive seconds, got {period!r}")
    if isinstance(parameters, str | bytes | Mapping) or not isinstance(parameters, Sequence):
        raise MotionContractError("PARAMETERS must be a list of Parameter or dicts")
    params = [Parameter.from_spec(p) for p in parameters]
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise MotionContractError(f"PARAMETERS repeat a name: {', '.join(names)}")
    return params


def module_declaration(module: Any) -> dict[str, Any]:
    """The keyword arguments of :class:`Motion` that a plugin module declares.

    Raises
    ------
    MotionContractError
        The module lacks a required attribute.
    """
    missing = [a for a in ("NAME", "TITLE", "DESCRIPTION", "positions") if not hasattr(module, a)]
    if not (hasattr(module, "PERIOD") or hasattr(module, "period")):
        missing.append("PERIOD or period()")
    if missing:
        raise MotionContractError(f"missing {', '.join(missing)}")
    return {
        "name": module.NAME,
        "title": module.TITLE,
        "description": module.DESCRIPTION,
        "parameters": getattr(module, "PARAMETERS", ()),
        "period": module.period if callable(getattr(module, "period", None)) else module.PERIOD,
        "positions": module.positions,
        "ejection": getattr(module, "EJECTION", None),
        **{what: getattr(module, what, None) for what in _OPTIONAL_FUNCTIONS},
    }


class Motion:
    """A cyclic motion of the control points, built from a plugin module.

    Parameters
    ----------
    name, title, description : str
    parameters : sequence of Parameter or dict
    period : float or callable(params) -> float
        Seconds per cycle.
    positions : callable(rest_controls, is_hull, t, params) -> (n, 3)
        The plugin's function; it receives copies of the arrays and validated ``params``.
    suggest_controls : callable(mesh_points) -> (k, 3), optional
    check_params : callable(params) -> None, optional
        Extra validation of the whole parameter dict; raises ``ValueError`` with one line.
    own_controls : callable(params) -> dict or None, optional
        Control points that belong to the motion itself for these parameters (a learned motion
        carries the controls it was fitted with): ``{"points": (n, 3), "is_hull": (n,),
        "labels": [...]}``, or ``None`` when the parameters bring none.
    ejection : (str, str), optional
        ``EJECTION = (fraction_parameter, basis_parameter)``, checked into :class:`EjectionSpec`
        (the ``ejection`` attribute, None when not given). ``positions`` always applies the
        fraction to the controls.
    record : callable(params, t, positions) -> dict, optional
        The parameters with the control pose ``positions`` ((n, 3) list) recorded at time
        ``t`` (the keyframes motion); ``Session.add_keyframe`` calls it.
    source : str
        Where the plugin came from (a path or an entry point), for messages.
    """

    def __init__(
        self,
        name: str,
        title: str,
        description: str,
        parameters: Sequence[Parameter | Mapping[str, Any]],
        period: float | Callable[[dict], float],
        positions: Callable[..., ArrayLike],
        suggest_controls: Callable[[NDArray[np.float64]], ArrayLike] | None = None,
        check_params: Callable[[dict], None] | None = None,
        source: str = "",
        own_controls: Callable[[dict], Any] | None = None,
        ejection: tuple[str, str] | None = None,
        record: Callable[[dict, float, list], dict] | None = None,
    ) -> None:
        functions = {"positions": positions, "suggest_controls": suggest_controls}
        functions.update(check_params=check_params, own_controls=own_controls, record=record)
        params = check_declaration(name, title, description, period, parameters, functions)
        #: True when the plugin scales by amplitude itself; otherwise the wrapper does.
        self._plugin_amplitude = any(p.name == "amplitude" for p in params)
        self.name = name
        self.title = title.strip()
        self.description = " ".join(description.split())
        self.parameters: tuple[Parameter, ...] = tuple(
            params if self._plugin_amplitude else [*params, AMPLITUDE]
        )
        self.source = source
        self._period = period
        self._positions = positions
        self._suggest = suggest_controls
        self._check = check_params
        self._own = own_controls
        self._record = record
        self.ejection: EjectionSpec | None = (
            None if ejection is None else EjectionSpec.declared(ejection, self.parameters)
        )
        #: Why the plugin was stopped (it exceeded its time limit), or None; a stopped motion
        #: fails at once from then on instead of making every frame wait for the limit.
        self.stopped: str | None = None

    @classmethod
    def from_module(cls, module: Any, source: str = "") -> Motion:
        """Build a motion from a plugin module (see :func:`module_declaration`)."""
        return cls(source=source, **module_declaration(module))

    def __repr__(self) -> str:
        return f"Motion({self.name!r}, source={self.source!r})"

    @property
    def has_suggest(self) -> bool:
        """True if the plugin can place free control points for a mesh."""
        return self._suggest is not None

    def parameter(self, name: str) -> Parameter:
        """The declared parameter called ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise MotionParameterError(_unknown(self, name))

    def defaults(self) -> dict[str, Any]:
        """Every parameter at its default."""
        return self.validate(None)

    def validate(self, params: Mapping[str, Any] | None) -> dict[str, Any]:
        """A complete, checked parameter dict: defaults filled in, strings parsed, ranges checked.

        Idempotent: a validated dict passes through unchanged.

        Raises
        ------
        MotionParameterError
            An unknown name or a value out of range, in one line listing what is allowed.
        """
        given = dict(params or {})
        known = {p.name for p in self.parameters}
        for key in given:
            if key not in known:
                raise MotionParameterError(_unknown(self, key))
        out = {
            p.name: p.coerce(given[p.name], self.name)
            if p.name in given
            else p.coerce(p.default, "")
            for p in self.parameters
        }
        if self._check is not None:
            try:
                call_plugin(self, "check_params", self._check, out)
            except MotionContractError as exc:
                # Parameters come from files (sessions, --set): a number of 400 digits
                # (OverflowError) or a list where a number belongs is the user's error too.
                if isinstance(exc.__cause__, (TypeError, ArithmeticError)):
                    raise MotionParameterError(
                        f"motion '{self.name}': {one_line(exc.__cause__)}"
                    ) from exc
                raise
        return out

    def period(self, params: Mapping[str, Any] | None = None) -> float:
        """Seconds per cycle for ``params`` (defaults filled in)."""
        if not callable(self._period):
            return float(self._period)
        value = call_plugin(self, "period", self._period, self.validate(params))
        return _checked_period(self.name, value)

    def positions(
        self,
        rest_controls: ArrayLike,
        is_hull: ArrayLike,
        t: float,
        params: Mapping[str, Any] | None = None,
    ) -> NDArray[np.float64]:
        """Control positions at time ``t``; hull rows are exactly their rest positions.

        Parameters
        ----------
        rest_controls : (n, 3) float
            Controls at rest (the pose in which the weights were computed).
        is_hull : (n,) bool
            True for the enclosing hull controls; these never move.
        t : float
            Seconds since the start of the cycle (any real; the motion repeats with its period).
        params : dict, optional
            Parameter values (validated here; missing ones take their defaults).

        Returns
        -------
        (n, 3) float64

        Raises
        ------
        MotionParameterError
            The plugin rejected the parameters for these controls (it raised ``ValueError``).
        MotionContractError
            The plugin raised anything else or returned a wrong shape or non-finite values.
        """
        rest, hull = _checked_rest(rest_controls, is_hull)
        p = self.validate(params)
        raw = call_plugin(
            self, "positions", self._positions, rest.copy(), hull.copy(), float(t), dict(p)
        )
        moved = _checked_positions(self.name, raw, rest.shape)
        if not self._plugin_amplitude:
            moved = rest + p["amplitude"] * (moved - rest)
        moved[hull] = rest[hull]
        return moved

    def suggest_controls(self, mesh_points: ArrayLike) -> NDArray[np.float64] | None:
        """Free control points the plugin suggests for this mesh, or None if it has no opinion.

        Parameters
        ----------
        mesh_points : (N, 3) float
            The mesh vertices at rest.

        Returns
        -------
        (k, 3) float64 or None
        """
        if self._suggest is None:
            return None
        pts = np.asarray(mesh_points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
            raise ValueError(
                f"mesh_points must be a finite non-empty (N, 3) array, got {pts.shape}"
            )
        raw = call_plugin(self, "suggest_controls", self._suggest, pts.copy())
        return None if raw is None else _checked_suggestion(self.name, raw)

    def own_controls(
        self, params: Mapping[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], list[str]] | None:
        """The motion's own rest controls for ``params`` (points, is_hull, labels), or None.

        A learned motion carries the controls it was fitted with, so replaying it needs no
        control file; other motions return None.
        """
        if self._own is None:
            return None
        raw = call_plugin(self, "own_controls", self._own, dict(self.validate(params)))
        return None if raw is None else _checked_own(self.name, raw)

    # ------------------------------------------------------------------ ejection fraction
    # Kept on Motion for medideform.ejection: each answers "no ejection" for a motion without.
    def ejection_asked(self, params: Mapping[str, Any]) -> float | None:
        """The ejection fraction ``params`` ask for, or None without ``EJECTION``."""
        return None if self.ejection is None else self.ejection.asked(params)

    def ejection_on_mesh(self, params: Mapping[str, Any]) -> bool:
        """True when ``params`` ask the MESH to eject ``ejection_asked`` (basis ``"mesh"``)."""
        return self.ejection is not None and self.ejection.on_mesh(params)

    def ejection_range(self) -> tuple[float, float]:
        """The declared range of the ejection fraction parameter (default 0..0.9)."""
        return self.ejection.low, self.ejection.high

    def with_controls_ejection(self, params: Mapping[str, Any], value: float) -> dict[str, Any]:
        """``params`` that make the controls eject ``value`` (basis ``"controls"``)."""
        return self.ejection.with_controls(params, value)

    # ------------------------------------------------------------------ recording poses
    @property
    def can_record(self) -> bool:
        """True if the motion records poses (``record``: the keyframes motion)."""
        return self._record is not None

    def record(self, params: Mapping[str, Any] | None, t: float, positions: ArrayLike) -> dict:
        """Validated parameters with the pose ``positions`` (n, 3) recorded at time ``t``."""
        if self._record is None:
            raise MotionContractError(f"motion '{self.name}' does not record poses")
        p = self.validate(params)
        pose = np.asarray(positions, dtype=np.float64).reshape(-1, 3).tolist()
        return self.validate(call_plugin(self, "record", self._record, dict(p), float(t), pose))

    def check(self) -> None:
        """Exercise the plugin once on a small synthetic organ (:func:`check_motion`)."""
        check_motion(self)


def call_plugin(motion: Motion, what: str, func: Callable[..., Any], *args: Any) -> Any:
    """``func(*args)``, a function of ``motion``'s plugin, under its time limit.

    Raises
    ------
    MotionTimeoutError
        It ran longer than ``time_limit_s(what)`` (``motion.stopped`` says so from then on) or
        the motion was stopped before.
    MotionParameterError
        It raised ``ValueError``: these parameters do not fit these controls.
    MotionContractError
        It raised anything else.
    """
    if motion.stopped is not None:
        raise MotionTimeoutError(motion.stopped)
    limit = time_limit_s(what)
    try:
        with time_limit(limit):
            return func(*args)
    except TimeLimitExceeded:
        motion.stopped = (
            f"motion '{motion.name}': {what}() ran longer than {limit:g} s (the time "
            f"limit) and was stopped; fix the plugin ({motion.source or motion.name})"
        )
        raise MotionTimeoutError(motion.stopped) from None
    except MedideformError:
        raise
    except ValueError as exc:
        # ValueError is the plugin's way to say "these parameters don't fit these controls".
        raise MotionParameterError(f"motion '{motion.name}': {one_line(exc)}") from exc
    except BaseException as exc:  # a broken plugin must not take the program down
        # A KeyboardInterrupt on the main thread may be the user's Ctrl-C: let it cancel.
        # Anywhere else (SystemExit, or an interrupt on a worker, which never receives
        # Ctrl-C) it is the plugin's own doing.
        if (
            isinstance(exc, KeyboardInterrupt)
            and threading.current_thread() is threading.main_thread()
        ):
            raise
        if isinstance(exc, GeneratorExit):
            raise
        raise MotionContractError(
            f"motion '{motion.name}': {what}() raised {type(exc).__name__}: {one_line(exc)}"
        ) from exc


def check_motion(motion: Motion) -> None:
    """Exercise a motion's plugin once on a small synthetic organ, as discovery does.

    Raises
    ------
    MotionContractError
        It raised, returned a wrong shape, moved out of the loop, or its defaults failed.
    """
    probe = _probe_points()
    p = motion.defaults()
    period = motion.period(p)
    rest, hull = _probe_controls()
    suggested = motion.suggest_controls(probe)
    if suggested is None or not len(suggested):
        suggested = 0.6 * probe[::40]  # a generic scatter of free controls inside the organ
    rest = np.vstack([rest, suggested])
    hull = np.concatenate([hull, np.zeros(len(suggested), dtype=bool)])
    for t in (0.0, 0.37 * period):
        a = motion.positions(rest, hull, t, p)
        b = motion.positions(rest, hull, t + period, p)
        # The loop must close; a loose bound here only catches plugins that ignore the period.
        if not np.allclose(a, b, rtol=0, atol=1e-6 * (1 + np.abs(rest).max())):
            raise MotionContractError(
                f"motion '{motion.name}': positions(t + period) differs from positions(t)"
            )


def _unknown(motion: Motion, key: str) -> str:
    allowed = ", ".join(
        f"{p.name} ({p.range_text()}{' ' + p.unit if p.unit else ''})" for p in motion.parameters
    )
    return f"unknown parameter '{key}' for motion '{motion.name}'; allowed: {allowed}"


def _checked_rest(
    rest_controls: ArrayLike, is_hull: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    # The caller's arrays (not the plugin's): a mismatch is a programming error, ValueError.
    rest = np.asarray(rest_controls, dtype=np.float64)
    hull = np.asarray(is_hull, dtype=bool)
    if rest.ndim != 2 or rest.shape[1] != 3 or hull.shape != (len(rest),):
        raise ValueError(f"rest_controls {rest.shape} and is_hull {hull.shape} do not match")
    if not np.isfinite(rest).all():
        raise ValueError("rest_controls contain non-finite values")
    return rest, hull


def _checked_period(name: str, value: Any) -> float:
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise MotionContractError(f"motion '{name}': period() returned {value!r}") from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise MotionContractError(f"motion '{name}': period() returned {value!r}, not positive")
    return seconds


def _checked_positions(name: str, raw: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    try:
        moved = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise MotionContractError(
            f"motion '{name}': positions() returned {type(raw).__name__}, not numbers"
        ) from None
    if moved.shape != shape:
        raise MotionContractError(
            f"motion '{name}': positions() returned shape {moved.shape}, expected {shape}"
        )
    if not np.isfinite(moved).all():
        raise MotionContractError(f"motion '{name}': positions() returned non-finite values")
    return moved


def _checked_suggestion(name: str, raw: Any) -> NDArray[np.float64]:
    out = np.array(raw, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 3 or not np.isfinite(out).all():
        raise MotionContractError(
            f"motion '{name}': suggest_controls() returned shape {out.shape}, "
            "expected (k, 3) finite"
        )
    return out


def _checked_own(
    name: str, raw: Any
) -> tuple[NDArray[np.float64], NDArray[np.bool_], list[str | None]]:
    try:
        pts = np.array(raw["points"], dtype=np.float64)
        hull = np.array(raw["is_hull"], dtype=bool)
    except (KeyError, TypeError, ValueError):
        raise MotionContractError(
            f"motion '{name}': own_controls() must return points and is_hull"
        ) from None
    if (
        pts.ndim != 2
        or pts.shape[1] != 3
        or hull.shape != (len(pts),)
        or not np.isfinite(pts).all()
    ):
        raise MotionContractError(
            f"motion '{name}': own_controls() returned points {pts.shape}, is_hull {hull.shape}"
        )
    labels = raw.get("labels") if isinstance(raw, Mapping) else None
    if not isinstance(labels, list) or len(labels) != len(pts):
        labels = [None] * len(pts)
    return pts, hull, [None if s is None else str(s) for s in labels]


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (the CLI prints errors as one line)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def _probe_points(n: int = 400) -> NDArray[np.float64]:
    # A prolate ellipsoid surface (a generic organ), sampled on a golden-angle spiral: no RNG.
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r = np.sqrt(1 - z**2)
    phi = k * math.pi * (3 - math.sqrt(5))
    return np.column_stack([30 * r * np.cos(phi), 25 * r * np.sin(phi), 45 * z])


def _probe_controls() -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    hull = np.array(
        [[x, y, z] for z in (-60, 60) for y in (-40, 40) for x in (-45, 45)], dtype=float
    )
    return hull, np.ones(8, dtype=bool)


# --- helpers for plugin authors ------------------------------------------------------------


def principal_frame(
    points: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Centroid and principal axes of a point set, with deterministic signs.

    Parameters
    ----------
    points : (m, 3) float

    Returns
    -------
    centroid : (3,) float64
    axes : (3, 3) float64
        Rows are unit directions by decreasing spread; each row's largest component is positive
        except the third, which completes a right-handed frame.
    spread : (3,) float64
        Standard deviation along each axis.
    """
    p = np.asarray(points, dtype=np.float64)
    centroid = p.mean(axis=0)
    if len(p) < 2:
        return centroid, np.eye(3), np.zeros(3)
    # Eigenvectors of the 3x3 scatter matrix: cheap for any number of points, three axes always.
    rel = p - centroid
    values, vectors = np.linalg.eigh(rel.T @ rel / len(p))
    order = np.argsort(values)[::-1]
    axes = vectors[:, order].T.copy()
    for i in range(2):
        if axes[i, np.argmax(np.abs(axes[i]))] < 0:
            axes[i] = -axes[i]
    axes[2] = np.cross(axes[0], axes[1])
    return centroid, axes, np.sqrt(np.clip(values[order], 0.0, None))


def axis_vector(spec: str) -> NDArray[np.float64]:
    """Unit vector for ``"+x"``, ``"-y"``, ``"z"`` and so on (LPS: +x left, +y posterior,
    +z superior)."""
    text = spec.strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    letter = text.lstrip("+-")
    if letter not in ("x", "y", "z"):
        raise ValueError(f"axis {spec!r} is not one of x, y, z with an optional sign")
    v = np.zeros(3)
    v["xyz".index(letter)] = sign
    return v


def rotate_about(vectors: ArrayLike, axis: ArrayLike, angles: ArrayLike) -> NDArray[np.float64]:
    """Rotate each vector about the unit ``axis`` by its angle (radians, right-hand rule).

    Parameters
    ----------
    vectors : (m, 3) float
    axis : (3,) float, unit length
    angles : (m,) or scalar float

    Returns
    -------
    (m, 3) float64
    """
    v = np.asarray(vectors, dtype=np.float64)
    k = np.asarray(axis, dtype=np.float64)
    a = np.broadcast_to(np.asarray(angles, dtype=np.float64), (len(v),))[:, None]
    cos, sin = np.cos(a), np.sin(a)
    return v * cos + np.cross(k, v) * sin + k * (v @ k)[:, None] * (1 - cos)


def smoothstep(x: ArrayLike) -> NDArray[np.float64]:
    """C2 ramp from 0 (x <= 0) to 1 (x >= 1): 6x^5 - 15x^4 + 10x^3."""
    u = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return u**3 * (u * (6 * u - 15) + 10)


def cycle_phase(t: float, period: float) -> float:
    """Fraction of the cycle at time ``t``, in [0, 1); exact for whole multiples of the period."""
    phase = math.fmod(float(t), float(period)) / float(period)
    if phase < 0:
        phase += 1.0  # may round up to exactly 1.0 for a tiny negative t
    return 0.0 if phase >= 1.0 else phase

"""Errors raised by graspsim, each naming the bad value and what is allowed."""

from __future__ import annotations


class GraspsimError(Exception):
    """Base class of every error graspsim raises on purpose."""


class ConfigError(GraspsimError, ValueError):
    """A parameter or option has a value that is not allowed.

    The message always reads ``<field>: got <value>; <what is allowed>``.
    """

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; {allowed}")


class SimulationDiverged(GraspsimError, RuntimeError):
    """A closed-loop run left the physical range (non-finite or runaway state)."""

    def __init__(self, time: float, state: tuple[float, ...], reason: str) -> None:
        self.time = time
        self.state = state
        self.reason = reason
        super().__init__(
            f"simulation diverged at t={time:.6g} s: {reason} "
            f"(x1={state[0]:.6g} m, x2={state[1]:.6g} m/s)"
        )


class SolverError(GraspsimError, RuntimeError):
    """A numerical solver did not converge; carries the solver's own status."""

    def __init__(self, solver: str, status: str, detail: str = "") -> None:
        self.solver = solver
        self.status = status
        super().__init__(f"{solver} did not converge: {status}" + (f" ({detail})" if detail else ""))


def require_positive(field: str, value: float) -> None:
    """Refuse a value that is not a finite number > 0."""
    if not _is_number(value) or not (value > 0.0) or value != value or value == float("inf"):
        raise ConfigError(field, value, "allowed: a finite number > 0")


def require_nonnegative(field: str, value: float) -> None:
    """Refuse a value that is not a finite number >= 0."""
    if not _is_number(value) or not (value >= 0.0) or value == float("inf"):
        raise ConfigError(field, value, "allowed: a finite number >= 0")


def require_choice(field: str, value: object, choices: tuple[str, ...]) -> None:
    """Refuse a value that is not one of ``choices``."""
    if value not in choices:
        raise ConfigError(field, value, "allowed: one of " + ", ".join(choices))


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class ControllerFailure(GraspsimError, RuntimeError):
    """A controller misbehaved in a run: it raised, returned a non-finite or non-scalar command, or
    exceeded the run's time limit. The run is recorded as failed with ``reason``; a sweep goes on."""

    def __init__(self, controller: str, reason: str, *, status: str = "controller_error") -> None:
        self.controller = controller
        self.reason = reason
        self.status = status
        super().__init__(f"controller {controller!r} failed: {reason}")

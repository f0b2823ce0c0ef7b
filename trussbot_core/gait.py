"""Tendon gaits: phases of tendons contracted together, each releasing as the next contracts.

One implementation serves the offline runs and the ROS ``gait_node``: a :class:`GaitPattern`
(what each phase commands, and how a phase ramps from the previous one per simulation step)
and a :class:`GaitPlan` + :class:`GaitSequencer` (the same pattern on a clock, in seconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class GaitError(ValueError):
    """A gait is inconsistent: the message names the field and what is allowed."""


@dataclass(frozen=True)
class GaitPattern:
    """Ring gait: ``phases`` (tendon names per phase); ``contracted``/``released``: maximum
    lengths (m) per tendon name; ``steps_per_phase``: simulation steps each phase lasts, the
    first ``ramp_steps`` of which move every tendon from the previous phase's target to its own.
    Validated at construction (GaitError)."""

    phases: tuple[tuple[str, ...], ...]
    contracted: dict[str, float]
    released: dict[str, float]
    steps_per_phase: int
    ramp_steps: int = 40

    def __post_init__(self) -> None:
        if not self.phases or not all(self.phases):
            raise GaitError(f"phases: every phase needs at least one tendon, got {self.phases!r}")
        for label, lengths in (("contracted", self.contracted), ("released", self.released)):
            missing = [n for n in self.tendons if n not in lengths]
            if missing:
                raise GaitError(f"{label}: no length for {missing}")
            bad = {n: lengths[n] for n in self.tendons if not (isinstance(lengths[n], (int, float)) and math.isfinite(lengths[n]))}
            if bad:
                raise GaitError(f"{label}: lengths must be finite numbers (m), got {bad}")
        if isinstance(self.steps_per_phase, bool) or not isinstance(self.steps_per_phase, int) or self.steps_per_phase < 1:
            raise GaitError(f"steps_per_phase: must be an integer >= 1, got {self.steps_per_phase!r}")
        if isinstance(self.ramp_steps, bool) or not isinstance(self.ramp_steps, int) or not 1 <= self.ramp_steps <= self.steps_per_phase:
            raise GaitError(f"ramp_steps: must be an integer in [1, steps_per_phase = {self.steps_per_phase}], got {self.ramp_steps!r}")

    @property
    def tendons(self) -> tuple[str, ...]:
        """Every gait tendon, in order of first appearance in the phases."""
        return tuple(dict.fromkeys(n for p in self.phases for n in p))

    def targets(self, phase: int | None) -> dict[str, float]:
        """Maximum length (m) of every gait tendon at the end of ``phase`` (wraps around;
        None: every tendon released)."""
        active = set(self.phases[phase % len(self.phases)]) if phase is not None else set()
        return {n: (self.contracted[n] if n in active else self.released[n]) for n in self.tendons}

    def ramped(self, step: int, start: dict[str, float] | None = None) -> dict[str, float]:
        """Commanded lengths (m) during ``step`` (0-based): each phase moves every tendon
        linearly from the previous phase's target to its own over its first ``ramp_steps``
        steps, then holds it (a servo winds and pays out at a finite rate; a step change would
        let one quasi-static step jump to an unrelated equilibrium). Phase 0 starts from
        ``start`` (name → m; default: its own targets, i.e. no ramp)."""
        phase, into = divmod(step, self.steps_per_phase)
        new = self.targets(phase)
        old = self.targets(phase - 1) if phase > 0 else {n: (start or new).get(n, v) for n, v in new.items()}
        f = min((into + 1) / self.ramp_steps, 1.0)
        return {n: old[n] + f * (new[n] - old[n]) for n in new}


@dataclass(frozen=True)
class GaitPlan:
    """A :class:`GaitPattern` on a clock: each phase lasts ``step_duration`` s; ``cycles``
    cycles (0 = forever)."""

    pattern: GaitPattern
    step_duration: float
    cycles: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_duration) and self.step_duration > 0.0):
            raise GaitError(f"step_duration: must be a finite duration > 0 s, got {self.step_duration!r}")
        if self.cycles < 0:
            raise GaitError(f"cycles: must be >= 0, got {self.cycles!r}")

    @property
    def phases(self) -> tuple[tuple[str, ...], ...]:
        return self.pattern.phases

    @property
    def tendons(self) -> tuple[str, ...]:
        return self.pattern.tendons

    def targets(self, phase: int | None) -> dict[str, float]:
        """Length of every gait tendon in ``phase`` (None: all released), m."""
        return self.pattern.targets(phase)


class GaitSequencer:
    """Phase clock of a :class:`GaitPlan` (pure; times in s of any monotonic clock)."""

    def __init__(self, plan: GaitPlan) -> None:
        self.plan = plan
        self.running = False
        self.cycle = 0
        self.phase = 0
        self._phase_start = 0.0

    def start(self, now: float) -> dict[str, float]:
        """Begin at cycle 0, phase 0; returns the phase's targets."""
        self.running, self.cycle, self.phase, self._phase_start = True, 0, 0, now
        return self.plan.targets(0)

    def stop(self) -> dict[str, float]:
        """Stop; returns the released targets."""
        self.running = False
        return self.plan.targets(None)

    def update(self, now: float) -> dict[str, float] | None:
        """Advance to ``now``; the new targets if the phase changed (released when done).

        A clock jump (backwards, or forwards by more than two phases, e.g. the first /clock
        message) restarts the current phase instead of skipping phases."""
        if now < self._phase_start or now > self._phase_start + 2.0 * self.plan.step_duration:
            self._phase_start = now
        changed = False
        while self.running and now >= self._phase_start + self.plan.step_duration:
            self._phase_start += self.plan.step_duration
            self.phase += 1
            changed = True
            if self.phase == len(self.plan.phases):
                self.phase = 0
                self.cycle += 1
                if self.plan.cycles and self.cycle >= self.plan.cycles:
                    return self.stop()
        return self.plan.targets(self.phase) if changed else None

    def contracted_now(self) -> list[str]:
        """The tendons the current phase contracts (none while stopped)."""
        return list(self.plan.phases[self.phase]) if self.running else []

"""Draw runs (speed profile and course) from a simulator preset's group description.

A group in ``data/sim/<preset>.yaml`` describes how its recordings vary; every range ``[lo, hi]``
is drawn uniformly. Courses:

- ``one_way``: one leg along the course axis, like the paper's runs from one end of a field to the
  other; with ``course_length_m`` the leg makes exactly that much progress along the axis and the
  speed follows from the duration;
- ``out_and_back``: legs along a course axis and back (U-turns alternating left/right), like driving
  a slalom up and down a field;
- ``random``: legs joined by turns of random angle, for varied headings.

Leg shapes: ``slalom`` (snake: heading swings ``2*pi*A/wavelength`` for lateral amplitude A),
``straight``, ``arc`` (a long smooth turn of ``arc_deg``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmigraph.errors import ConfigError
from wmigraph.sim.motion import HeadingPath, LegPiece, SpeedProfile, TurnPiece

MAX_SWING_RAD = np.deg2rad(70.0)


@dataclass
class RunSpec:
    """Everything that defines one simulated run's motion (errors are drawn later, from its seed)."""

    name: str
    split: str | None
    speed: SpeedProfile
    path: HeadingPath
    description: dict


def _uniform(rng, spec, key, default=None):
    value = spec.get(key, default)
    if value is None:
        raise ConfigError(f"simulator group {spec.get('name', '?')!r}: missing {key!r}")
    if isinstance(value, (int, float)):
        return float(value)
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"simulator group {spec.get('name', '?')!r}: {key!r} must be a number or [lo, hi]") from None
    return float(rng.uniform(lo, hi)) if hi > lo else lo


def _speed_profile(group, standstill_s, rng) -> SpeedProfile:
    """Standstill, ``speed_changes + 1`` cruise levels, standstill. Optional (the ``robust``
    preset): ``start_standstill_s`` (a long first rest), ``creep`` (``at_s``, ``distance_m``,
    ``hold_s``: a slow roll inside the first rest, as a car creeping while parked) and ``stops``
    (a count of mid-run rests of ``stop_s`` each, between cruise levels)."""
    duration = _uniform(rng, group, "duration_s")
    transition = _uniform(rng, group, "speed_transition_s", 2.0)
    n_levels = int(group.get("speed_changes", 0)) + 1
    speeds = [_uniform(rng, group, "speed_mps") for _ in range(n_levels)]
    first = _uniform(rng, group, "start_standstill_s", standstill_s)
    start = [(first, 0.0)]
    if "creep" in group:
        creep = group["creep"]
        at, hold = _uniform(rng, creep, "at_s"), _uniform(rng, creep, "hold_s")
        # Distance of (ramp up, hold, ramp down) at speed v is v * (hold + transition).
        v = _uniform(rng, creep, "distance_m") / (hold + transition)
        start = [(at, 0.0), (hold, v), (first - at - hold - 2.0 * transition, 0.0)]
        if start[-1][0] <= 0:
            raise ConfigError(f"simulator group {group.get('name', '?')!r}: creep does not fit in start_standstill_s")
    n_stops = int(round(_uniform(rng, group, "stops", 0)))
    stops = [_uniform(rng, group, "stop_s") for _ in range(n_stops)]
    hold_total = (
        duration
        - sum(d for d, _ in start)
        - standstill_s
        - sum(stops)
        - (len(start) + n_levels + 2 * n_stops) * transition
    )
    if hold_total <= 0:
        raise ConfigError(f"simulator group {group.get('name', '?')!r}: duration_s too short for the standstills")
    fractions = rng.dirichlet(np.full(n_levels + n_stops, 4.0))
    cruise = [(hold_total * f, speeds[i % n_levels]) for i, f in enumerate(fractions)]
    # Stops go between cruise levels (never first or last).
    middle = []
    after = set(rng.choice(np.arange(1, len(cruise)), size=n_stops, replace=False).tolist()) if n_stops else set()
    for i, level in enumerate(cruise):
        if i in after:
            middle.append((stops.pop(), 0.0))
        middle.append(level)
    return SpeedProfile(start + middle + [(standstill_s, 0.0)], transition)


def rest_intervals_s(speed: SpeedProfile) -> list[list[float]]:
    """The intervals [s] where the profile holds speed 0 (the vehicle at rest, for checks)."""
    return [[float(t0), float(t1)] for t0, t1, v0, v1, _ in speed.segments if v0 == 0.0 and v1 == 0.0 and t1 > t0]


def _leg(group, shape, length, heading, rng):
    if shape == "slalom":
        amplitude = _uniform(rng, group, "slalom_amplitude_m")
        wavelength = _uniform(rng, group, "slalom_wavelength_m")
        swing = min(2.0 * np.pi * amplitude / wavelength, MAX_SWING_RAD)
        return LegPiece(length, heading, swing, wavelength)
    if shape == "straight":
        return LegPiece(length, heading)
    if shape == "arc":
        delta = np.deg2rad(_uniform(rng, group, "arc_deg", [90, 360])) * rng.choice([-1.0, 1.0])
        radius = _uniform(rng, group, "arc_radius_m", [1.0, 3.0])
        return TurnPiece(abs(delta) * radius, heading, delta)
    raise ConfigError(f"simulator group {group.get('name', '?')!r}: unknown leg shape {shape!r}")


def _course(group, distance_m, rng) -> list:
    course = group.get("course", "out_and_back")
    shapes = group.get("shapes", {"slalom": 1.0})
    names = list(shapes)
    probs = np.array([float(shapes[k]) for k in names])
    probs = probs / probs.sum()
    heading = np.deg2rad(_uniform(rng, group, "axis_heading_deg", 0.0))
    if course == "one_way":
        shape = names[int(rng.choice(len(names), p=probs))]
        return [_leg(group, shape, distance_m, heading, rng)]
    pieces, covered, turn_sign = [], 0.0, 1.0
    while covered < distance_m:
        shape = names[int(rng.choice(len(names), p=probs))]
        leg = _leg(group, shape, _uniform(rng, group, "leg_length_m"), heading, rng)
        pieces.append(leg)
        covered += leg.length_m
        heading = leg.end_heading_rad
        if covered >= distance_m:
            break
        radius = _uniform(rng, group, "turn_radius_m", [0.5, 1.0])
        if course == "out_and_back":
            delta = np.pi * turn_sign
            turn_sign = -turn_sign
        elif course == "random":
            delta = np.deg2rad(_uniform(rng, group, "turn_deg", [30, 180])) * rng.choice([-1.0, 1.0])
        else:
            raise ConfigError(f"simulator group {group.get('name', '?')!r}: unknown course {course!r}")
        turn = TurnPiece(abs(delta) * radius, heading, delta)
        pieces.append(turn)
        covered += turn.length_m
        heading = turn.end_heading_rad
    # Trim the final piece so the course length equals the distance the speed profile drives.
    excess = covered - distance_m
    last = pieces.pop()
    remaining = last.length_m - excess
    if isinstance(last, LegPiece):
        pieces.append(LegPiece(remaining, last.heading_rad, last.swing_rad, last.wavelength_m))
    else:
        pieces.append(LegPiece(remaining, last.heading_rad))
    return pieces


def _leg_for_progress(leg: LegPiece, progress_m: float) -> LegPiece:
    """The same slalom leg, lengthened so that it advances ``progress_m`` along its mean heading."""
    length = progress_m
    for _ in range(4):  # the envelope depends a little on the length: a few fixed-point steps
        trial = LegPiece(length, leg.heading_rad, leg.swing_rad, leg.wavelength_m)
        s = np.linspace(0.0, length, 20001)
        along = np.cos(trial.heading(s)[0] - leg.heading_rad)
        progress = float(np.sum(0.5 * (along[1:] + along[:-1]) * np.diff(s)))
        length *= progress_m / progress
    return LegPiece(length, leg.heading_rad, leg.swing_rad, leg.wavelength_m)


def _fixed_course_run(group, standstill_s, rng):
    """A one-way course of given progress; the cruise speed follows from the duration."""
    if int(group.get("speed_changes", 0)):
        raise ConfigError(
            f"simulator group {group.get('name', '?')!r}: course_length_m does not combine with speed_changes"
        )
    duration = _uniform(rng, group, "duration_s")
    transition = _uniform(rng, group, "speed_transition_s", 2.0)
    leg = _course(group, 1.0, rng)[0]
    if not isinstance(leg, LegPiece):
        raise ConfigError(f"simulator group {group.get('name', '?')!r}: course_length_m needs slalom or straight legs")
    leg = _leg_for_progress(leg, _uniform(rng, group, "course_length_m"))
    hold = duration - 2.0 * standstill_s - 2.0 * transition
    if hold <= 0:
        raise ConfigError(f"simulator group {group.get('name', '?')!r}: duration_s too short for the standstills")
    # Distance of (ramp up, hold, ramp down) at speed v is v * (hold + transition).
    speed = SpeedProfile(
        [(standstill_s, 0.0), (hold, leg.length_m / (hold + transition)), (standstill_s, 0.0)], transition
    )
    return speed, [leg]


def draw_run(group: dict, name: str, standstill_s: float, rng: np.random.Generator) -> RunSpec:
    """Draw one run of ``group``."""
    if "course_length_m" in group:
        if group.get("course") != "one_way":
            raise ConfigError(f"simulator group {group.get('name', '?')!r}: course_length_m needs course: one_way")
        speed, pieces = _fixed_course_run(group, standstill_s, rng)
    else:
        speed = _speed_profile(group, standstill_s, rng)
        pieces = _course(group, speed.distance_m, rng)
    description = {
        "group": group.get("name"),
        "course": group.get("course", "out_and_back"),
        "duration_s": speed.t_end_s,
        "distance_m": speed.distance_m,
        "speed_levels_mps": [lv for _, _, lv, lv2, _ in speed.segments if lv == lv2 and lv > 0],
        "pieces": [{"type": type(p).__name__, **{k: float(v) for k, v in vars(p).items()}} for p in pieces],
    }
    return RunSpec(name=name, split=group.get("split"), speed=speed, path=HeadingPath(pieces), description=description)

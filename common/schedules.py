"""Linear schedules (epsilon, learning rate)."""


def linear(start: float, end: float, duration: float, t: float) -> float:
    """start at t <= 0, end at t >= duration, linear in between."""
    if duration <= 0 or t >= duration:
        return end if t >= 0 else start
    if t <= 0:
        return start
    return start + (end - start) * (t / duration)

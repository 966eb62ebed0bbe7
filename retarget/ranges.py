"""The ranges that keep every FK value and the solver's arithmetic finite.

A file or a setting outside them is refused where it is read, with a one-line error
naming the file and line or the key (docs/pipeline.md "Ranges"). No real capture or
job comes near them: they sit far enough inside float64 that sums over 20,000 bones and
the squares of the distances between the results cannot overflow.
"""

#: |x| of any number in a clip file (an ASF, AMC or BVH length, direction component,
#: position, translation [file units] or angle [its angle unit]; joint limits may be
#: inf), in a pipeline file, or in a file it names (target CSV rows, mesh vertices once
#: placed [m]). With the ranges below, a bone of the largest length in the largest unit
#: is 1e22 m, 20,000 of them 2e26 m, and its square 4e52: finite, far from 1.8e308
MAX_VALUE = 1e9
#: [m per file unit] the length units a skeleton may have (a micrometre to 10 km), so
#: an ASF ``:units length`` L = 0.0254 / (m per unit) lies in 2.54e-6 .. 25400
METRES_PER_UNIT_RANGE = (1e-6, 1e4)
#: [frames/s] frame rates (``[input] fps``, a BVH ``Frame Time`` = 1 / fps)
FPS_RANGE = (0.1, 1e5)
#: [frames] ``blend_frames`` of a contact or of ``[feet]`` (a ramp is B weights per
#: window: a huge B must not allocate gigabytes); 100,000 is 14 minutes at 120 frames/s
MAX_BLEND_FRAMES = 100_000


def check_metres_per_unit(value, key: str = "metres_per_unit") -> float:
    """``value`` [m per file unit] when it is a number in METRES_PER_UNIT_RANGE, else a
    ConfigError naming ``key`` (the pipeline key or the command-line option)."""
    from .errors import ConfigError

    lo, hi = METRES_PER_UNIT_RANGE
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise ConfigError(key, f"must be {lo:g} to {hi:g} [m per file unit], got {value!r}", value=value)
    return float(value)

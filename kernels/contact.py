"""Contact acceleration while the layer rests on the plate (docs/model.md, "The drive").

Between landing and take-off the layer moves with the plate z_p = A sin(omega t), so its
acceleration relative to free fall, in units of g, is

    gamma(t) = 1 - Gamma sin(omega t)        (effect ``contact`` on, layer on the plate)
    gamma(t) = 0                             (in flight, or effect off)

It enters eq1b as -gamma(t) S(h_x). The impact itself is the exact kick in ``kick.py``.
Evaluated in float64 (t is float64 in the kernels), returned in float64.
"""
import warp as wp


@wp.func
def contact_acceleration(gamma_plate: wp.float64, omega: wp.float64, t: wp.float64):
    """1 - Gamma sin(omega t)."""
    return wp.float64(1.0) - gamma_plate * wp.sin(omega * t)

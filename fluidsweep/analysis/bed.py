"""Bulk measures of a packed bed."""

import math

import numpy as np


def packing_fraction(x, radius, box, margin_diameters: float = 2.0) -> float:
    """Solid volume fraction of the bed's interior.

    Counts the spheres whose centres lie in a horizontal band that excludes `margin_diameters`
    diameters next to the floor and below the bed's free surface (taken as the 95th percentile of
    the centre heights), so that neither the floor's layering nor the loose top skews it. Returns
    NaN for a bed too shallow to have an interior.
    """
    x = np.asarray(x)
    r = np.asarray(radius)
    d = 2.0 * r.max()
    y_lo = margin_diameters * d
    y_hi = np.percentile(x[:, 1], 95) - margin_diameters * d
    if y_hi <= y_lo:
        return math.nan
    inside = (x[:, 1] >= y_lo) & (x[:, 1] < y_hi)
    solid = (4.0 / 3.0 * math.pi * r[inside] ** 3).sum()
    return float(solid / (box[0] * box[2] * (y_hi - y_lo)))

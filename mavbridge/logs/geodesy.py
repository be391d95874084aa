"""Positions from a global fix: local ENU about the first fix (flat earth, WGS-84 radii).

north = (lat - lat0) M(lat0), east = (lon - lon0) N(lat0) cos((lat + lat0) / 2), with the WGS-84
meridional and prime-vertical radii at the first fix: the equirectangular approximation
ArduPilot uses for its own local offsets. Against an exact tangent-plane ENU the horizontal
error is about d^2 tan(lat) / (2 R): 1 mm at 100 m, 9 cm at 1 km, 2 m at 5 km at 47 deg latitude
(degE7 resolution adds 1.1 cm).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["geodetic_to_local_enu"]

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def geodetic_to_local_enu(lat_deg, lon_deg, up, lat0: float, lon0: float) -> np.ndarray:
    """Flat-earth local ENU about (lat0, lon0) (equirectangular, WGS-84 radii at lat0).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, (N,)
        Latitude and longitude, degrees.
    up : array_like, (N,)
        The height to use as z (m), e.g. above home.
    lat0, lon0 : float
        Origin, degrees.

    Returns
    -------
    ndarray, (N, 3)
        East, north, up (m). Accuracy: see the module docstring.
    """
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    s = math.sin(math.radians(lat0))
    w = 1.0 - _WGS84_E2 * s * s
    m_radius = _WGS84_A * (1.0 - _WGS84_E2) / w ** 1.5
    n_radius = _WGS84_A / math.sqrt(w)
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0  # across the antimeridian
    north = np.radians(lat - lat0) * m_radius
    east = np.radians(dlon) * n_radius * np.cos(np.radians((lat + lat0) / 2.0))
    return np.column_stack([east, north, np.asarray(up, dtype=float)])

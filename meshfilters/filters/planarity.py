"""Planarity l_i (paper Sec. 4.2) as a filter."""
from __future__ import annotations

import numpy as np

from .. import meshset as mds
from ..core.planarity import planarity, planarity_radius
from ..params import Param
from ..registry import register

NAME = "compute_scalar_by_planarity_per_vertex"


@register(
    name=NAME,
    display_name="Relief: Per Vertex Planarity",
    description=(
        "Signed distance from each vertex to the least-squares plane of its neighbours (the paper's "
        "planarity l_i), positive where the vertex sticks out along its normal. Neighbours are the "
        "k-ring, or all vertices within 'radius' when radius > 0. Writes the attribute relief_planarity."
    ),
    params=(
        Param("rings", "int", 2, "Ring size of the neighbourhood (the paper uses the 2-ring).", low=1, high=10),
        Param("radius", "float", 0.0, "Metric neighbourhood radius in mesh units; 0 = use rings.", low=0.0),
        Param("to_quality", "bool", False, "Also write the planarity into vertex quality."),
    ),
    returns=("min", "max", "mean_abs"),
)
def _planarity_filter(ms, rings, radius, to_quality):
    mds.scan_mesh(ms, NAME)
    V, F, N = mds.vertices(ms), mds.faces(ms), mds.normals(ms)
    l = planarity_radius(V, N, radius) if radius > 0 else planarity(V, F, N, rings)
    mds.set_scalar(ms, mds.PLANARITY, l)
    if to_quality:
        mds.set_quality(ms, l)
    return {"min": float(l.min()), "max": float(l.max()), "mean_abs": float(np.abs(l).mean())}

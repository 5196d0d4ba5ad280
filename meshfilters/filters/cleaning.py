"""The spike repair (:mod:`meshfilters.core.despike`) as a cleaning filter."""
from __future__ import annotations

from .. import meshset as mds
from ..core.despike import SPIKE_SIGMAS, find_spikes, repaired_normals
from ..params import Param
from ..registry import register

NAME = "meshing_repair_spike_vertices"


@register(
    name=NAME,
    display_name="Relief: Repair Spike Vertices",
    description=(
        "Moves each spike -- a single vertex that stands out from every one of its neighbours, from their "
        "least-squares plane and from their own planarity by 'threshold' times the larger of the scan's "
        "noise sigma and the ring's own spread (a scanner's glint or a bad depth count) -- to its "
        "neighbours' centroid. Two spikes side by side are read as a pair; ridges, step edges, smooth caps, a "
        "step's foot, clusters of three and vertices with fewer than 4 neighbours are left as they are. The "
        "normals round a moved vertex are recomputed, every other kept. The relief filters after it "
        "see the scan with its spikes repaired."
    ),
    params=(
        Param("threshold", "float", SPIKE_SIGMAS, "How far a spike stands out, in noise sigmas of the scan "
              "(at 8 none of the generator's clean scans has one).", low=3.0, high=1000.0),
        Param("select", "bool", False, "Select the repaired vertices (and nothing else), to look at them."),
    ),
    returns=("spikes", "noise_sigma"),
)
def _spike_filter(ms, threshold, select):
    mds.scan_mesh(ms, NAME)
    V, F = mds.vertices(ms), mds.faces(ms)
    rep = find_spikes(V, F, threshold)
    if rep.count:
        N = mds.normals(ms)  # MeshLab recomputes every normal when the vertices move: keep the scan's own
        V = rep.applied(V)
        mds.set_vertices(ms, V)
        mds.set_normals(ms, repaired_normals(V, F, N, rep.spike))
    if select:
        mds.set_selection(ms, rep.spike)
    return {"spikes": rep.count, "noise_sigma": rep.sigma}

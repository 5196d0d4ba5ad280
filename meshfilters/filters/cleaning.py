"""The spike repair (:mod:`meshfilters.core.despike`) as a cleaning filter."""
from __future__ import annotations

from .. import meshset as mds
from ..core.despike import SPIKE_SIGMAS, find_spikes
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
        "neighbours' centroid. Ridges, step edges, smooth caps and a step's foot are left as they are, and so "
        "are two spikes side by side and vertices with fewer than 4 neighbours. The relief filters after it "
        "see the scan with its spikes repaired."
    ),
    params=(
        Param("threshold", "float", SPIKE_SIGMAS, "How far a spike stands out, in noise sigmas of the scan "
              "(at 8 no vertex of a clean scan is moved).", low=3.0, high=1000.0),
        Param("select", "bool", False, "Select the repaired vertices (and nothing else), to look at them."),
    ),
    returns=("spikes", "noise_sigma"),
)
def _spike_filter(ms, threshold, select):
    mds.scan_mesh(ms, NAME)
    rep = find_spikes(mds.vertices(ms), mds.faces(ms), threshold)
    if rep.count:
        mds.set_vertices(ms, rep.applied(mds.vertices(ms)))
    if select:
        mds.set_selection(ms, rep.spike)
    return {"spikes": rep.count, "noise_sigma": rep.sigma}

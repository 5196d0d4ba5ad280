"""Synthetic relief scans with exact ground truth.

A synthetic scan is a triangle mesh sampled from a smooth *background* surface
(plane, cylinder, dome, turned-up lid) on which a *relief* (a figure, a word of
block letters, a raised plaque, or nothing) is superimposed as an offset height field along the
background's outward normal, then perturbed by Gaussian scanner noise: by
default depth noise along the background normal (``noise_model="normal"``),
optionally isotropic (``noise_model="isotropic"``) or shared between
neighbours (``noise_model="correlated"``, as an interpolated or filtered height
map has it).  Because everything is built analytically from surface coordinates
``(s, t)`` (in mm), the truth of every vertex is known exactly: the noiseless
foot point on the background, the outward normal there, the signed relief
height, the relief label, and the background areas an outer contour of the
relief would miss (internal holes and pockets behind narrow mouths).

Construction
------------
1. A jittered grid of ``(s, t)`` samples covers the background patch (uniform
   jitter of +-0.35 of the local spacing, plus a smooth ~0.83-1.23 density
   variation).  Each grid cell is split into two triangles along the diagonal
   chosen by the Delaunay (incircle) criterion, or -- when jitter makes the
   cell non-convex -- along the only valid diagonal.  This gives an irregular,
   locally Delaunay, consistently oriented triangulation in O(n) time
   (``scipy.spatial.Delaunay`` alone needs ~35 s for 2M points).
2. The background map ``B(s, t)`` and its outward unit normal ``N(s, t)`` are
   evaluated with exact formulas.
3. The relief footprint is a signed distance function (negative inside) of
   discs and capsules (union = min, subtraction = max(a, -b)).  The height is
   ``h = relief_height * S(-sdf) * top(s, t)`` with ``S`` the flank's rise
   (default the clamped smoothstep over 0.4 mm; ``flank=`` picks one of
   :data:`FLANKS`: a wider smoothstep, a bevel, a quarter round, a wall, a
   bas-relief) and ``top`` a smooth sculpted field (constant plus a few
   Gaussians), ``top >= 0.35``.  ``engraved=True`` negates ``h``.
   ``coverage=`` crops the patch to a background ring around the relief.
   ``cut=`` ends it inside the relief, which then runs off the scan's edge.
4. Vertices are ``B + h * N + noise``.  The default noise model
   (``noise_model="normal"``) is a scanner's depth noise: Gaussian along the background normal (the line of
   sight of a scanner facing the surface; a GelSight or structured-light
   height map has its noise in depth, its samples on the pixel grid).  The
   ``isotropic`` model adds the same sigma on all three axes: its tangential
   part moves a sample along the surface while its truth stays at the
   pre-noise position, so near the relief boundary the truth label of a
   sample is no longer a property of the scan (with the exact boundary known,
   classifying by the observed position gives IoU ~0.976 on the figure and
   ~0.937 on the lettering at sigma 0.08).  It is kept for robustness studies.

:func:`with_spikes` throws a share of a scan's vertices off its surface (a
scanner's outliers), marking them in ``truth['spike']``.

:func:`make_coin` builds a disc-shaped scan of a coin's face (rim, bas-relief
portrait, legend, date) on a tilted, optionally bowl-shaped field, in mm or in
a height map's pixel and depth-count units; a :class:`CoinDesign` sets its parts'
sizes and heights, and :func:`random_design` draws one.

Modules
-------
``backgrounds``  the background surfaces: domains, exact points and normals.
``shapes``       2-D signed-distance primitives, glyphs and the figure / lettering / plaque designs.
``flanks``       flank profiles: how a relief rises from its footprint's edge.
``reliefs``      relief fields: label, height profile, hidden and outer truth.
``coin_design``  the coin's face: rim, portrait, legend and date; :class:`CoinDesign`.
``sampling``     jittered grid, locally Delaunay triangulation, scanner noise.
``scans``        :class:`SyntheticScan`, :func:`make_scan`, :func:`make_background_test`.
``coins``        :func:`make_coin`.
``io``           :func:`save_scan` (binary PLY + ``.truth.npz``), :func:`load_truth`.

The package is pure numpy/scipy (plyfile, imported by :func:`save_scan` only).
"""

from __future__ import annotations

from .backgrounds import BACKGROUNDS, background_domain, background_surface
from .coin_design import CoinDesign, random_design
from .coins import SAMPLINGS as COIN_SAMPLINGS
from .coins import UNITS as COIN_UNITS
from .coins import make_coin
from .flanks import FLANKS, STEP_WIDTH
from .io import load_truth, save_scan
from .reliefs import RELIEFS, relief_fields
from .sampling import NOISE_MODELS
from .scans import SPIKE_DIRECTIONS, SyntheticScan, make_background_test, make_scan, with_spikes

__all__ = [
    "BACKGROUNDS",
    "RELIEFS",
    "FLANKS",
    "NOISE_MODELS",
    "COIN_SAMPLINGS",
    "COIN_UNITS",
    "STEP_WIDTH",
    "SyntheticScan",
    "make_scan",
    "make_coin",
    "CoinDesign",
    "random_design",
    "make_background_test",
    "with_spikes",
    "SPIKE_DIRECTIONS",
    "save_scan",
    "load_truth",
    "background_domain",
    "background_surface",
    "relief_fields",
]

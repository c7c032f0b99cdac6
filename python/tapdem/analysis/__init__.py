"""Post-processing of tapdem snapshots and series: packing (bulk and Voronoi solids fraction), MSD
and bulk movement (thesis Sec. 2.5, 2.6 and Eq. 3.1), relaxation-law fits (Sec. 1.2.2), ordered
structure (Steinhardt bond order, freud), plateaus and densification jumps (Sec. 3.2), and crystal
lattices for tests.

Everything here is a function of arrays: nothing imports the Fortran core, the run files, the
simulation or the figures, so everything works on synthetic data (docs/analysis.md). Run files are
read by :mod:`tapdem.rundata`, which hands their arrays to these functions; :mod:`tapdem.figures`
draws the results.
"""

from . import fits, lattices, msd, order, packing, plateaus
from .fits import LAWS, LawFit, RelaxationFit, fit_ensemble_case, fit_relaxation
from .order import STRUCTURES, BondOrder, OrderSeries, order_series, reference_values
from .plateaus import Jump, Plateau, PlateauAnalysis, find_plateaus
from .lattices import lattice, packing_fraction, touching_radius
from .msd import (
    MSDResult,
    ThesisMSD,
    bulk_movement,
    bulk_movement_per_tap,
    mean_squared_displacement,
    per_tap,
    thesis_msd,
    thesis_msd_total,
    unwrap,
)
from .packing import (
    BulkPacking,
    bulk_packing,
    bulk_solids_fraction,
    fill_height,
    sphere_slab_volume,
    spherical_cap_volume,
    voronoi_cell_volumes,
    voronoi_solids_fraction,
)

__all__ = [
    "fits", "lattices", "msd", "order", "packing", "plateaus",
    "LAWS", "LawFit", "RelaxationFit", "fit_ensemble_case", "fit_relaxation",
    "STRUCTURES", "BondOrder", "OrderSeries", "order_series", "reference_values",
    "Jump", "Plateau", "PlateauAnalysis", "find_plateaus",
    "lattice", "packing_fraction", "touching_radius",
    "MSDResult", "ThesisMSD", "bulk_movement", "bulk_movement_per_tap", "mean_squared_displacement",
    "per_tap", "thesis_msd", "thesis_msd_total", "unwrap",
    "BulkPacking", "bulk_packing", "bulk_solids_fraction", "fill_height", "sphere_slab_volume",
    "spherical_cap_volume", "voronoi_cell_volumes", "voronoi_solids_fraction",
]

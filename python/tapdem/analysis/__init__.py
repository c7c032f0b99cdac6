"""Post-processing of tapdem snapshots and series: packing (bulk and Voronoi solids fraction), MSD
and bulk movement (thesis Sec. 2.5, 2.6 and Eq. 3.1), relaxation-law fits (Sec. 1.2.2), ordered
structure (Steinhardt bond order, freud), plateaus and densification jumps (Sec. 3.2), and crystal
lattices for tests.

Nothing here imports the Fortran core, so everything works on synthetic data (docs/analysis.md).
"""

from . import fits, lattices, msd, order, packing, plateaus
from .fits import LAWS, LawFit, RelaxationFit, fit_ensemble_case, fit_relaxation, fit_run
from .order import STRUCTURES, BondOrder, OrderSeries, order_per_tap, reference_values
from .plateaus import Jump, Plateau, PlateauAnalysis, find_plateaus, find_run_plateaus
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
    "LAWS", "LawFit", "RelaxationFit", "fit_ensemble_case", "fit_relaxation", "fit_run",
    "STRUCTURES", "BondOrder", "OrderSeries", "order_per_tap", "reference_values",
    "Jump", "Plateau", "PlateauAnalysis", "find_plateaus", "find_run_plateaus",
    "lattice", "packing_fraction", "touching_radius",
    "MSDResult", "ThesisMSD", "bulk_movement", "bulk_movement_per_tap", "mean_squared_displacement",
    "per_tap", "thesis_msd", "thesis_msd_total", "unwrap",
    "BulkPacking", "bulk_packing", "bulk_solids_fraction", "fill_height", "sphere_slab_volume",
    "spherical_cap_volume", "voronoi_cell_volumes", "voronoi_solids_fraction",
]

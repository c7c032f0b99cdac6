"""tapdem: discrete element simulation of tapped granular beds.

A Fortran core (Walton-Braun normal and Walton tangential contacts, velocity-Verlet, Verlet table
with the thesis's trigger distance) driven from Python. See docs/architecture.md.

>>> import tapdem
>>> scene = tapdem.Scene()                      # the thesis bed: 3456 spheres, 12 d x 12 d, periodic, p = 20
>>> sim = tapdem.Simulation.on_lattice(scene.replace(n_particles=144, box=(0.12, 0.4, 0.12)))
>>> sim.step(100)
>>> sim.positions.shape
(144, 3)

The experiment of the thesis, one realization (docs/protocol.md)::

    sim = tapdem.Simulation(scene)
    sim.pour(seed=3)                       # seeded random pour, settled until at rest
    record = sim.tap()                     # one tap, relaxed until the bulk is at rest: TapRecord
    record = sim.tap(relax=tapdem.THESIS_RELAX)    # the thesis's fixed tpour
    thesis, options = tapdem.thesis_protocol(scene)  # the thesis protocol as it was: p = 40, fixed tpour, no knob
    run = tapdem.Run.create(scene, "run.h5")   # the same, written to HDF5 with checkpoints
    run.run(100)
    tapdem.open_run("run.h5").series["solids_fraction"]

Ensembles of realizations on Dask (docs/ensembles.md)::

    tapdem ensemble inputs/ch4_periodic.in --realizations 5 --taps 100 --out ens --walls periodic solid
    ens = tapdem.open_ensemble("ens")
    c = ens["periodic_vertical_G3"]
    c.mean["solids_fraction"], c.ci95["solids_fraction"], c.count["solids_fraction"]
"""

from .errors import (
    InputError,
    NamelistError,
    NumericalError,
    StateError,
    TapdemError,
    TapdemIOError,
    TapdemMemoryError,
)
from .scene import THESIS_KNOBS, THESIS_STEPS_PER_COLLISION, Scene
from .simulation import ALL_AT_REST, THESIS_RELAX, PourRecord, RelaxPolicy, Simulation, TapRecord
from .runfile import open_run
from .experiment import Run, RunInterrupted, RunOptions, gamma_ramp, thesis_protocol
from .ensemble import open_ensemble

__version__ = "0.1.0"


def build_info() -> dict:
    """The build this tapdem is: ``version``, ``git_commit`` (``git describe --dirty`` of the source
    tree when the build was configured), ``fortran_compiler``, ``build_type``, ``march``, ``openmp``."""
    from . import _buildinfo

    return {"version": _buildinfo.VERSION, "git_commit": _buildinfo.GIT_COMMIT,
            "fortran_compiler": _buildinfo.FORTRAN_COMPILER, "build_type": _buildinfo.BUILD_TYPE,
            "march": _buildinfo.MARCH, "openmp": _buildinfo.OPENMP}


__all__ = [
    "Scene",
    "Simulation",
    "RelaxPolicy",
    "THESIS_RELAX",
    "THESIS_KNOBS",
    "THESIS_STEPS_PER_COLLISION",
    "thesis_protocol",
    "ALL_AT_REST",
    "TapRecord",
    "PourRecord",
    "Run",
    "RunOptions",
    "RunInterrupted",
    "open_run",
    "open_ensemble",
    "gamma_ramp",
    "TapdemError",
    "InputError",
    "NamelistError",
    "StateError",
    "NumericalError",
    "TapdemIOError",
    "TapdemMemoryError",
    "__version__",
    "build_info",
]

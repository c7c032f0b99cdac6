"""tapdem: discrete element simulation of tapped granular beds.

A Fortran core (Walton-Braun normal and Walton tangential contacts, velocity-Verlet, Verlet table
with the thesis's trigger distance) driven from Python. See docs/architecture.md.

>>> import tapdem
>>> scene = tapdem.Scene()                      # the thesis bed: 3456 spheres, 12 d x 12 d, periodic
>>> sim = tapdem.Simulation.on_lattice(scene.replace(n_particles=144, box=(0.12, 0.4, 0.12)))
>>> sim.step(100)
>>> sim.positions.shape
(144, 3)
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
from .scene import Scene
from .simulation import Simulation

__version__ = "0.1.0"

__all__ = [
    "Scene",
    "Simulation",
    "TapdemError",
    "InputError",
    "NamelistError",
    "StateError",
    "NumericalError",
    "TapdemIOError",
    "TapdemMemoryError",
    "__version__",
]

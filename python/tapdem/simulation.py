"""Simulation: the state of one bed and the stepping of it, all inside the Fortran core.

The core holds one simulation per process (the legacy code's common state); creating a second
:class:`Simulation` retires the first, whose methods then raise :class:`tapdem.StateError`.
Every array property returns a fresh float64 copy with shape (N, 3) or (N,), so nothing a user
holds can dangle when the core reallocates.
"""

from __future__ import annotations

import numpy as np

from . import _backend
from .errors import InputError, StateError
from .scene import Scene

__all__ = ["Simulation", "TAP_DIRECTION_CODES"]

#: tap direction name -> core code (fortran/params.f90)
TAP_DIRECTION_CODES = {"vertical": 1, "horizontal": 2}


class Simulation:
    """One bed of spheres under a :class:`Scene`.

    Parameters
    ----------
    scene : Scene
        Contact law, box, walls and time step.
    positions : array_like, shape (N, 3)
        Sphere centres [m]; y is vertical and the floor is at y = 0. With periodic walls x and z
        are wrapped into the box.
    velocities, angular_velocities : array_like, shape (N, 3), optional
        Full-step values at t = 0 [m/s, rad/s]; zero by default.
    radii : array_like, shape (N,), optional
        Sphere radii [m]; by default ``scene.radii()`` when N equals the scene's particle count,
        otherwise ``scene.radius`` for every sphere (single-group scenes only).

    Notes
    -----
    One call of :meth:`step` runs, for each step, entirely in Fortran::

        v(n+1/2) = v(n-1/2) + (F(n)/m + g) dt        # kick (w likewise with T/I)
        x(n+1)   = x(n) + v(n+1/2) dt                # drift, MSD sums
        t += dt; move floor and walls; wrap periodic positions
        rebuild the Verlet table if the trigger distance is reached
        F(n+1) from the contacts at x(n+1)
    """

    _owner: "Simulation | None" = None

    def __init__(self, scene: Scene, positions, velocities=None, angular_velocities=None, radii=None):
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a tapdem.Scene, got {type(scene).__name__}")
        pos = np.asarray(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise InputError(f"positions: expected an array of shape (N, 3) with N >= 1, got {pos.shape}")
        n = pos.shape[0]
        vel = np.zeros((n, 3)) if velocities is None else velocities
        spin = np.zeros((n, 3)) if angular_velocities is None else angular_velocities
        if radii is None:
            if n == scene.total_particles:
                radii = scene.radii()
            elif not scene.extra_groups:
                radii = np.full(n, scene.radius)
            else:
                raise InputError(
                    f"radii: {n} positions but the scene has {scene.total_particles} particles in "
                    f"{len(scene.groups)} groups; pass radii explicitly"
                )
        _backend.parse(scene.to_namelist_text())
        _backend.setup(pos, vel, spin, radii)
        self._scene = scene
        self._n = n
        Simulation._owner = self

    @classmethod
    def on_lattice(cls, scene: Scene, seed: int | None = None) -> "Simulation":
        """The scene's spheres on a jittered simple cubic lattice from the floor up, at rest.

        A reproducible loose start for settling runs (the seeded random pour is the experiment
        protocol's job). ``seed`` defaults to ``scene.seed``.
        """
        _backend.parse(scene.to_namelist_text())
        pos, radii = _backend.lattice(scene.total_particles, scene.seed if seed is None else int(seed))
        return cls(scene, pos, radii=radii)

    # ------------------------------------------------------------------ ownership

    def _live(self) -> None:
        if Simulation._owner is not self:
            raise StateError(
                "this Simulation is no longer active: the Fortran core holds one simulation per process "
                "and a newer Simulation replaced it"
            )

    def close(self) -> None:
        """Release the core's memory; the object cannot be used afterwards."""
        if Simulation._owner is self:
            _backend.release()
            Simulation._owner = None

    # ------------------------------------------------------------------ stepping

    def step(self, n: int = 1) -> None:
        """Advance ``n`` velocity-Verlet steps (all in Fortran)."""
        self._live()
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"step: n must be an integer >= 0, got {n!r}")
        _backend.step(int(n))

    def start_tap(self, direction: str = "vertical", gamma: float | None = None) -> None:
        """Begin one half-sine tap of the floor (and walls, per the scene) at the current time.

        The motion lasts 1/(2f); step through it (and the relaxation) with :meth:`step`.
        ``gamma`` defaults to ``scene.gamma``.
        """
        self._live()
        if direction not in TAP_DIRECTION_CODES:
            raise InputError(f"direction: must be 'vertical' or 'horizontal', got {direction!r}")
        g = self._scene.gamma if gamma is None else float(gamma)
        _backend.start_tap(TAP_DIRECTION_CODES[direction], g)

    # ------------------------------------------------------------------ state (copies)

    def _state(self) -> dict[str, np.ndarray]:
        self._live()
        return _backend.get_state(self._n)

    @property
    def scene(self) -> Scene:
        return self._scene

    @property
    def n_particles(self) -> int:
        return self._n

    @property
    def positions(self) -> np.ndarray:
        """Sphere centres (N, 3) [m], wrapped into the box in periodic directions."""
        return self._state()["positions"]

    @property
    def unwrapped_positions(self) -> np.ndarray:
        """Sphere centres (N, 3) [m] with periodic image shifts undone."""
        return self._state()["unwrapped_positions"]

    @property
    def images(self) -> np.ndarray:
        """Periodic image counters (N, 3), int."""
        return self._state()["images"]

    @property
    def velocities(self) -> np.ndarray:
        """Full-step velocities (N, 3) [m/s]: v(n-1/2) + a(n) dt/2."""
        return self._state()["velocities"]

    @property
    def angular_velocities(self) -> np.ndarray:
        """Full-step angular velocities (N, 3) [rad/s]."""
        return self._state()["angular_velocities"]

    @property
    def radii(self) -> np.ndarray:
        return self._state()["radii"]

    @property
    def forces(self) -> np.ndarray:
        """Contact forces (N, 3) at the current positions [N] (gravity not included)."""
        self._live()
        return _backend.get_forces(self._n)[0]

    @property
    def torques(self) -> np.ndarray:
        """Contact torques (N, 3) [N m]."""
        self._live()
        return _backend.get_forces(self._n)[1]

    def scalars(self) -> dict[str, float]:
        """Clocks, energies and contact counts in one dict (see ``tapdem._backend.SCALARS``)."""
        self._live()
        return _backend.scalars()

    @property
    def dt(self) -> float:
        """Time step [s]."""
        self._live()
        return _backend.clocks()[1]

    @property
    def time(self) -> float:
        """Simulated time since set-up [s]."""
        self._live()
        return _backend.clocks()[0]

    @property
    def step_count(self) -> int:
        self._live()
        return _backend.clocks()[2]

    @property
    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy at the current full step [J]."""
        return self.scalars()["kinetic_energy"]

    @property
    def elastic_energy(self) -> float:
        """Recoverable elastic energy stored in the contacts [J]."""
        return self.scalars()["elastic_energy"]

    # ------------------------------------------------------------------ MSD (thesis Eq. 2.8)

    @property
    def msd_sums(self) -> np.ndarray:
        """Thesis MSD running sums per direction (x, y, z) [m^2] since the last reset."""
        self._live()
        return _backend.msd()[0]

    @property
    def msd_steps(self) -> int:
        self._live()
        return _backend.msd()[1]

    def enable_msd(self, on: bool = True) -> None:
        """Switch the MSD accumulation inside the integration step on or off."""
        self._live()
        _backend.msd(enable=1 if on else 0)

    def reset_msd(self) -> None:
        self._live()
        _backend.msd(reset=True)

    # ------------------------------------------------------------------ diagnostics

    def check_neighbour_table(self) -> tuple[int, int]:
        """O(N^2) audit: (contacts missing from the Verlet table or wall lists, all contacts)."""
        self._live()
        return _backend.check_table()

    def _set_full_model(self, full: bool) -> None:
        """Testing aid: evaluate the full model even where the scene makes it zero."""
        self._live()
        _backend.set_shortcuts(not full)

"""The fused pair kernel (fortran/pair_kernel.f90) against the reference pair loop through the
scalar contact laws (fortran/contact_law.f90), and its cube root against libm.

The fused kernel is the default; the analytic tests of test_contact_law.py run through it. Here it
must reproduce the reference loop's forces, torques and contact histories from the same state to
rounding, in every mode the laws have (periodic or solid walls, constant or slope unloading,
gamma = 1/3 through the cube root or another gamma through pow, a bed settling or being tapped).
"""

import numpy as np
import pytest

import tapdem
from tapdem import _backend


def _scene(**kw):
    base = dict(n_particles=180, box=(0.12, 0.5, 0.12), friction=0.1, wall_friction=0.3,
                steps_per_collision=tapdem.THESIS_STEPS_PER_COLLISION)
    base.update(kw)
    return tapdem.Scene(**base)


CASES = {
    "periodic, settling": (dict(), False),
    "periodic, tapped": (dict(), True),
    "solid-moving walls, tapped": (dict(lateral_walls="solid-moving"), True),
    "slope unloading": (dict(slope_mode=True), True),
    "gamma 0.4 (pow)": (dict(tangential_exponent=0.4), True),
    "high friction": (dict(friction=1.0, wall_friction=1.0), True),
}


def _continue(scene, arrays, meta, kernel, steps=1):
    """The checkpoint arrays after `steps` steps from (arrays, meta) with the given pair kernel."""
    sim = tapdem.Simulation.restore(scene, arrays, meta)
    sim._set_pair_kernel(kernel)
    sim.step(steps)
    out, _ = sim.checkpoint()
    sim.close()
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_kernel_reproduces_the_reference_loop(case):
    """One step from the same state through the fused kernel and through the reference loop.
    Both call the laws of fortran/contact_law.f90 (tests/test_fortran_layout.py: there is no
    other copy), so a law changed there changes both paths; what this test guards is that they
    still agree to rounding, including the one place a path can differ, the roundings chosen by
    the laws' ``fused`` argument (a unit vector by a reciprocal square root or by a division,
    the Coulomb test on squares or on the norm)."""
    changes, tap = CASES[case]
    scene = _scene(**changes)
    sim = tapdem.Simulation.on_lattice(scene)
    sim.step(80000)                          # 0.54 s: fallen from the lattice, 440 contacts, settling
    if tap:
        sim.start_tap("vertical")
        sim.step(150)                        # the floor has just struck the bed
    arrays, meta = sim.checkpoint()
    sim.close()
    fused = _continue(scene, arrays, meta, "fused")
    ref = _continue(scene, arrays, meta, "reference")

    hist_f, hist_r = fused["core/pair_history"], ref["core/pair_history"]
    touching = hist_r[0] > 0                 # delta_max > 0: the pair is in contact
    assert touching.sum() > 100, "the bed should have many contacts"
    sliding_or_loaded = np.abs(hist_r[1:4]).max(axis=0) > 0
    assert sliding_or_loaded.sum() > 100, "tangential forces should be loaded"

    # positions come from the forces of the step before: identical
    assert np.array_equal(fused["core/positions"], ref["core/positions"])
    fscale = np.abs(ref["core/forces"]).max()
    tscale = np.abs(ref["core/torques"]).max()
    np.testing.assert_allclose(fused["core/forces"], ref["core/forces"], rtol=0, atol=1e-11 * fscale)
    np.testing.assert_allclose(fused["core/torques"], ref["core/torques"], rtol=0, atol=1e-11 * tscale)
    # histories: delta_max, S, T*, N_old to rounding; the branch direction exactly
    for row in range(hist_r.shape[0]):
        scale = max(np.abs(hist_r[row]).max(), 1e-300)
        np.testing.assert_allclose(hist_f[row], hist_r[row], rtol=0, atol=1e-10 * scale, err_msg=f"history {row}")
    assert np.array_equal(fused["core/pair_direction"], ref["core/pair_direction"])
    assert np.array_equal(fused["core/table_partner"], ref["core/table_partner"])


def test_fused_kernel_follows_the_reference_trajectory():
    """Over 2000 steps of a tap the two kernels' trajectories stay together: the last-bit
    differences of single forces do not grow into a different motion this early."""
    scene = _scene()
    sim = tapdem.Simulation.on_lattice(scene)
    sim.step(80000)                          # 0.54 s: fallen from the lattice, 440 contacts, settling
    sim.start_tap("vertical")
    arrays, meta = sim.checkpoint()
    sim.close()
    pos = {kernel: _continue(scene, arrays, meta, kernel, steps=2000)["core/positions"]
           for kernel in ("fused", "reference")}
    moved = np.abs(pos["reference"] - arrays["core/positions"]).max()
    assert moved > 1e-4                       # the bed moved by more than the tolerance below
    assert np.abs(pos["fused"] - pos["reference"]).max() < 1e-9


def test_cube_root_is_within_one_ulp():
    rng = np.random.default_rng(7)
    x = np.concatenate([
        rng.uniform(0.0, 1.0, 100_000)[1:] + 1e-300,
        2.0 ** rng.uniform(-126, 127, 100_000),
        rng.uniform(0.999, 1.001, 10_000),
        np.nextafter(1.0, [0.0, 2.0]),
        [2.0**-126, 2.0**127 * 0.999],
    ])
    x = x[(x >= 2.0**-126) & (x <= 2.0**127)]
    exact = np.cbrt(x.astype(np.longdouble)).astype(np.float64)   # correctly rounded from 64-bit
    got = _backend.cbrt(x)
    ulps = np.abs(got - exact) / np.spacing(exact)
    assert ulps.max() <= 1.0
    assert np.mean(got == exact) > 0.8
    cubes = np.array([1.0, 8.0, 27.0, 64.0, 0.125, 1e-9, 1e9])
    np.testing.assert_array_equal(_backend.cbrt(cubes), np.array([1.0, 2.0, 3.0, 4.0, 0.5, 1e-3, 1e3]))


def test_pair_kernel_choice_is_checked():
    sim = tapdem.Simulation.on_lattice(_scene(n_particles=20))
    with pytest.raises(ValueError, match="pair kernel"):
        sim._set_pair_kernel("fast")
    sim.close()


def test_inner_list_changes_no_bit_and_is_used():
    """The fused kernel measures gaps only over its inner list (pairs of the Verlet table closer
    than a quarter of the search distance when the list was made) until the accumulated largest
    displacement reaches half that skin. Against measuring the whole table at every step: the
    same trajectory bit for bit through a fall, a landing and a tap, with the list remade many
    times and far shorter than the table."""
    scene = _scene(gamma=6.0)
    runs = []
    for inner in (True, False):
        made_before = _backend.inner_list_stats()[1]
        sim = tapdem.Simulation.on_lattice(scene)
        sim._set_inner_list(inner)
        sim.step(20000)
        sim.start_tap("vertical")
        sim.step(6000)
        length, made = _backend.inner_list_stats()
        made -= made_before
        pairs = sim.scalars()["table_pairs"]
        runs.append((sim.positions, sim.velocities, sim.angular_velocities, length, made, pairs,
                     sim.scalars()["table_rebuilds"]))
        sim.close()
    (p1, v1, w1, length, made, pairs, rebuilds), (p0, v0, w0, length0, made0, _, _) = runs
    assert np.array_equal(p1, p0) and np.array_equal(v1, v0) and np.array_equal(w1, w0)
    assert length0 == -1 and made0 <= 1             # the table-wide run: only at set-up, before the switch
    assert 0 < length < 0.8 * pairs
    assert made > 3 * rebuilds                       # remade between table rebuilds too

"""The tap waveforms (docs/model.md §5, D7): the thesis's half-sine and one full cycle, as in the
Chicago experiments (Knight et al. 1995, Phys. Rev. E 51, 3957; Nowak et al. 1998, Phys. Rev. E
57, 1971), each of peak acceleration Gamma g.

The full cycle is the floor position X(t) = A (1 - cos(w t)) over 0 <= t <= 1/f, w = 2 pi f,
A = Gamma g / w^2: it starts and ends at rest at zero displacement, its velocity A w sin(w t) is
continuous, and its acceleration A w^2 cos(w t) peaks at +-Gamma g. A sphere resting on the floor
leaves it for good when the floor's acceleration falls to -g, at w t_l = arccos(-1/Gamma), with the
floor's speed A w sin(w t_l) = (Gamma g / w) sqrt(1 - 1/Gamma^2), after a chatter set off by the
acceleration step Gamma g at the start (the launch test below).
"""

import math

import numpy as np
import pytest

import tapdem
from contact_scenes import R, scene
from tapdem.errors import InputError
from tapdem.simulation import SERIES_DTYPES, series_dtypes

G = 9.81
L = 0.1  # box side of contact_scenes.scene [m]


def full_sine(sc, t):
    """Closed form of the full-cycle tap: displacement and velocity at time t after its start."""
    w = 2 * math.pi * sc.tap_frequency
    a = sc.gamma * G / w**2
    inside = (t >= 0) & (w * t < 2 * math.pi)
    return np.where(inside, a * (1 - np.cos(w * t)), 0.0), np.where(inside, a * w * np.sin(w * t), 0.0)


def floor_track(sc, steps):
    """Floor displacement after each of `steps` steps of a vertical tap begun at t = 0 (a single
    sphere high in the box, never near the floor)."""
    sim = tapdem.Simulation(sc, [[L / 2, 0.09, L / 2]])
    t0 = sim.time
    sim.start_tap("vertical")
    ys, ts, moving = [], [], []
    for _ in range(steps):
        sim.step(1)
        sc_ = sim.scalars()
        ys.append(sc_["floor_y"])
        ts.append(sim.time - t0)
        moving.append(sc_["tap_in_progress"])
    return sim, np.array(ts), np.array(ys), np.array(moving)


def test_full_sine_floor_follows_the_closed_form_and_ends_at_rest_at_zero():
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), tap_waveform="full-sine", gamma=3.0)
    dt = sc.dt
    period = 1 / sc.tap_frequency
    n_motion = math.ceil(period / dt)
    sim, t, y, moving = floor_track(sc, n_motion + 5)
    x, v = full_sine(sc, t)
    a_amp = sc.gamma * G / (2 * math.pi * sc.tap_frequency) ** 2
    # displacement: the closed form at every step, to rounding
    np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * a_amp)
    # it ends at rest at zero displacement after one period (not after the half period)
    assert y.max() == pytest.approx(2 * a_amp, rel=1e-6)
    assert np.all(moving[: n_motion - 1] == 1) and np.all(moving[n_motion:] == 0)
    assert np.all(y[n_motion - 1:] == 0.0)
    # velocity over a step (the floor's mean velocity, docs/model.md §4) against V(t - dt/2)
    vm = np.diff(np.concatenate([[0.0], y])) / dt
    vmax = a_amp * 2 * math.pi * sc.tap_frequency
    np.testing.assert_allclose(vm[: n_motion - 1], full_sine(sc, t - dt / 2)[1][: n_motion - 1],
                               rtol=0, atol=1e-5 * vmax)
    assert abs(vm[0]) < 1e-3 * vmax and abs(vm[n_motion - 1]) < 1e-3 * vmax, "no velocity jump at either end"
    # peak acceleration Gamma g, upward at the start and the end, downward at the middle
    acc = np.diff(vm[: n_motion]) / dt
    assert acc.max() == pytest.approx(sc.gamma * G, rel=1e-3)
    assert acc.min() == pytest.approx(-sc.gamma * G, rel=1e-3)


def test_half_sine_is_still_the_default_and_lasts_half_a_period():
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), gamma=3.0)
    assert sc.tap_waveform == "half-sine" and "tapwave" not in sc.to_namelist_text()
    n_half = math.ceil(0.5 / sc.tap_frequency / sc.dt)
    _, t, y, moving = floor_track(sc, n_half + 3)
    w = 2 * math.pi * sc.tap_frequency
    a_amp = sc.gamma * G / w**2
    np.testing.assert_allclose(y[: n_half - 1], a_amp * np.sin(w * t[: n_half - 1]), rtol=0, atol=1e-12 * a_amp)
    assert np.all(moving[n_half:] == 0) and np.all(y[n_half - 1:] == 0.0)
    assert sc.tap_motion_time == pytest.approx(0.5 / sc.tap_frequency)
    assert sc.replace(tap_waveform="full-sine").tap_motion_time == pytest.approx(1 / sc.tap_frequency)


@pytest.mark.parametrize("gamma", [2.0, 3.0])
def test_full_sine_launches_a_resting_sphere_at_the_analytic_time_and_speed(gamma):
    """A sphere resting on the floor (static overlap m g/skn1b) rides the floor up.

    The floor's acceleration steps from 0 to Gamma g at the start. The contact reloads elastically
    below its largest overlap (Walton-Braun, docs/model.md §2: slope k2, no loss), so the step rings
    it without decay: its force swings by +-Gamma m g about the quasi-static m g (1 + Gamma cos w t),
    and first drops to zero when 1 + Gamma cos(w t_1) - Gamma = 0, at a minimum of the ring, within
    one ring period 2 pi sqrt(m/k2) after t_1, at the floor's speed. The last contact (the sphere
    leaves for good) ends near the rigid-body launch, when the floor decelerates at g: at
    w t_l = arccos(-1/Gamma), with the floor's speed (Gamma g/w) sqrt(1 - 1/Gamma^2), within two
    ring periods and 2.5 % (the chatter in between). Then it flies freely."""
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), lateral_walls="solid", tap_waveform="full-sine",
               gamma=gamma)
    sim = tapdem.Simulation(sc, [[L / 2, R - sc.mass() * G / sc.wall_normal_stiffness, L / 2]])
    sim.step(200)
    assert abs(sim.velocities[0, 1]) < 1e-3, "setup: the sphere rests on the floor"
    dt = sim.dt
    w = 2 * math.pi * sc.tap_frequency
    t_ring = 2 * math.pi * math.sqrt(sc.mass() * sc.wall_restitution**2 / sc.wall_normal_stiffness)
    t_1 = math.acos(1 - 1 / gamma) / w
    t_l = math.acos(-1 / gamma) / w
    v_l = gamma * G / w * math.sqrt(1 - 1 / gamma**2)
    v_floor = lambda t: gamma * G / w * math.sin(w * t)  # noqa: E731
    t0 = sim.time
    sim.start_tap("vertical")
    first = last = None
    for _ in range(round(0.8 / sc.tap_frequency / dt)):
        sim.step(1)
        t = sim.time - t0
        if sim.forces[0, 1] == 0:
            if first is None:
                first = (t, sim.velocities[0, 1])
        else:
            last = (t, sim.velocities[0, 1])
    assert t_1 - dt <= first[0] <= t_1 + t_ring + dt
    assert first[1] == pytest.approx(v_floor(first[0]), rel=1e-2)
    assert last[0] == pytest.approx(t_l, abs=2 * t_ring)
    assert last[1] == pytest.approx(v_l, rel=2.5e-2)
    # free flight since the last contact
    t = sim.time - t0
    assert sim.velocities[0, 1] == pytest.approx(last[1] - G * (t - last[0]), abs=1e-3 * v_l)


def test_the_waveform_is_recorded_with_every_tap():
    sc = scene(n_particles=1, gravity=(0.0, -G, 0.0), tap_waveform="full-sine", gamma=2.0, relaxation_time=0.02)
    sim = tapdem.Simulation(sc, [[L / 2, R - sc.mass() * G / sc.wall_normal_stiffness, L / 2]])
    rec = sim.tap(relax=tapdem.THESIS_RELAX)
    assert rec.waveform == 2 and rec.steps == math.ceil(1 / sc.tap_frequency / sc.dt) + round(0.02 / sc.dt)
    assert series_dtypes(sc)["waveform"] == np.int64 and "waveform" not in SERIES_DTYPES
    half = sc.replace(tap_waveform="half-sine")
    assert "waveform" not in series_dtypes(half)
    assert tapdem.Simulation(half, sim.positions).tap(relax=tapdem.THESIS_RELAX).waveform == 1


def test_a_bad_waveform_is_refused_by_name():
    with pytest.raises(InputError, match=r"tap_waveform \(tapwave\): must be one of 'half-sine', 'full-sine', got 'square'"):
        scene(tap_waveform="square")
    text = scene().to_namelist_text() + "&var tapwave = 'square' /\n"
    with pytest.raises(InputError, match=r"tap_waveform \(tapwave\).*'half-sine' or 'full-sine'.*square"):
        tapdem.Scene.from_namelist_text(text)
    sc = tapdem.Scene.from_namelist_text(scene().to_namelist_text() + "&var tapwave = 'full-sine' /\n")
    assert sc.tap_waveform == "full-sine" and "tapwave = 'full-sine'" in sc.to_namelist_text()

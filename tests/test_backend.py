"""The f2py surface (tapdem._backend over fortran/api.f90): every call names the scene it acts on,
a stale scene is refused, a scene is parsed once, and the codes and slots shared across the
boundary mean on the Python side what they mean in the core."""

from __future__ import annotations

import numpy as np
import pytest

import tapdem
from tapdem import _backend
from tapdem.simulation import TAP_DIRECTION_CODES

R = 0.01


def test_a_freed_or_made_up_scene_token_is_refused():
    token = _backend.parse(tapdem.Scene().to_namelist_text())
    assert _backend.time_step(token) == tapdem.Scene().dt
    _backend.free(token)
    kept = tapdem.Scene(restitution=0.8)  # a live scene, in the slot the freed one had (or another)
    for call in (lambda: _backend.time_step(token), lambda: _backend.pour(token, 10, 1),
                 lambda: _backend.lattice(token, 10, 1), lambda: _backend.get_real(token, "elast"),
                 lambda: _backend.setup(token, [[0.1, 0.1, 0.1]], [[0, 0, 0]], [[0, 0, 0]], [R])):
        with pytest.raises(tapdem.StateError, match="names no live scene"):
            call()
    assert kept._token[0] == token[0]  # the freed slot is used again, under a new serial
    with pytest.raises(tapdem.StateError, match="names no live scene"):
        _backend.time_step((kept._token[0], kept._token[1] + 1000))  # the slot of a live scene, another serial


def test_each_call_acts_on_the_scene_it_names_whatever_was_parsed_last():
    small = tapdem.Scene(radius=0.005, n_particles=20, box=(0.06, 0.3, 0.06))
    big = tapdem.Scene(radius=0.01, n_particles=20, box=(0.12, 0.5, 0.12))  # parsed after `small`
    assert small.dt < big.dt
    assert _backend.time_step(small._token) == small.dt
    _, _, radii = _backend.pour(small._token, 20, 3)
    assert np.all(radii == 0.005)
    sim = tapdem.Simulation.on_lattice(small)
    assert sim.dt == small.dt and np.all(sim.radii == 0.005)
    assert tapdem.Simulation.on_lattice(big).dt == big.dt


def test_a_scene_is_parsed_once_and_a_simulation_never_parses_it_again(monkeypatch):
    calls = []
    parse = _backend.parse
    monkeypatch.setattr(_backend, "parse", lambda *a, **k: calls.append(a) or parse(*a, **k))
    scene = tapdem.Scene(n_particles=30, box=(0.1, 0.4, 0.1), settle_time=0.05, relaxation_time=0.02)
    assert len(calls) == 1
    sim = tapdem.Simulation(scene)
    sim.pour(seed=2)
    assert scene.dt == sim.dt
    arrays, meta = sim.checkpoint()
    again = tapdem.Simulation.restore(scene, arrays, meta)
    again.tap(relax_time=0.02)
    assert len(calls) == 1


def test_a_copied_or_pickled_scene_gets_its_own_token():
    import copy
    import pickle

    scene = tapdem.Scene(restitution=0.8)
    for other in (copy.copy(scene), copy.deepcopy(scene), pickle.loads(pickle.dumps(scene))):
        assert other == scene and other.dt == scene.dt
        assert other._token != scene._token
        assert _backend.time_step(other._token) == scene.dt


def test_error_codes_of_the_core_map_to_their_exceptions():
    named = _backend.codes("errors")
    assert set(named) - {"ok"} == set(_backend._ERROR_CLASSES)
    assert int(named["ok"]) == 0 and len({int(v) for v in named.values()}) == len(named)
    # each kind of failure raised by the core arrives as its class
    with pytest.raises(tapdem.NamelistError):
        _backend.parse("t\n\n&var ntcol = forty /\n")
    with pytest.raises(tapdem.InputError) as exc:
        _backend.parse("t\n\n&var elast = 2 /\n")
    assert type(exc.value) is tapdem.InputError
    with pytest.raises(tapdem.StateError):
        _backend.time_step((10**6, 1))


def two_spheres(**kw):
    scene = tapdem.Scene(n_particles=2, box=(0.1, 0.2, 0.1), friction=0.0, wall_friction=0.0, **kw)
    # both press on the floor a little, and sphere 0 touches sphere 1 from the side
    pos = [[0.05 - 2 * R + 1e-5, R - 1e-6, 0.05], [0.05, R - 1e-6, 0.05]]
    vel = [[0.1, 0.0, 0.0], [0.0, 0.0, -0.03]]
    return tapdem.Simulation(scene, pos, velocities=vel)


def test_scalar_slots_mean_what_their_names_say():
    sim = two_spheres()
    sim.step(3)
    s = sim.scalars()
    assert s["time"] == sim.time == pytest.approx(3 * sim.scene.dt, rel=1e-12)
    assert s["dt"] == sim.scene.dt and s["steps"] == sim.step_count == 3
    m = sim.scene.mass()
    v = sim.velocities
    assert s["kinetic_energy"] == pytest.approx(0.5 * m * np.sum(v * v), rel=1e-12)
    x = sim.positions
    gap = 2 * R - np.linalg.norm(x[0] - x[1])
    assert s["particle_contacts"] == 1 and s["wall_contacts"] == 2 and s["table_pairs"] >= 1
    floor = R - x[:, 1]
    assert s["max_overlap"] == pytest.approx(max(gap, floor.max()), rel=1e-12)
    assert s["gravitational_energy"] == pytest.approx(m * 9.81 * np.sum(x[:, 1]), rel=1e-12)
    assert s["tap_in_progress"] == 0 and s["floor_y"] == 0 and s["boundary_work"] == 0
    sim.start_tap("vertical")
    sim.step(200)
    s = sim.scalars()
    assert s["tap_in_progress"] == 1 and s["floor_y"] > 0 and s["floor_x"] == 0 and s["wall_x"] == 0
    assert s["boundary_work"] != 0


def test_cycle_slots_mean_what_their_names_say():
    sim = two_spheres()
    sim.begin_tap(relax_time=0.01)
    assert not sim.advance(50)
    p = sim.cycle_progress
    assert p["label"] == 1 and p["steps"] == 50 and p["relax_steps"] == 0 and not p["done"]
    st = _backend.cycle_state()
    assert st["relax_max"] == round(0.01 / sim.dt) and st["phase"] == int(_backend.codes("phases")["moving"])
    while not sim.advance(10_000):
        pass
    st = _backend.cycle_state()
    assert st["phase"] == _backend.PHASE_DONE and st["relax_steps"] == st["relax_max"]
    rec = sim.finish()
    assert rec.tap == 1 and rec.relax_steps == st["relax_max"] and rec.steps == st["steps"]
    assert rec.max_overlap == st["max_overlap"] and rec.at_rest == 0 and st["at_rest"] is False


def test_directions_and_relax_defaults_are_the_cores():
    core = {k: int(v) for k, v in _backend.codes("directions").items()}
    assert TAP_DIRECTION_CODES == {k: core[k] for k in ("vertical", "horizontal")}
    relax = _backend.codes("relax")
    policy = tapdem.RelaxPolicy()
    assert (policy.rest_ke, policy.rest_speed, policy.check_interval, policy.rest_checks, policy.overlap_limit) \
        == (1.0e-6, 0.05, 0.01, 3, 0.2)
    assert policy.rest_ke == float(relax["rest_ke"]) and policy.rest_checks == int(relax["rest_checks"])
    # how a relaxation ends by default: one definition (tapdem_cycle), for RelaxPolicy() and tapdem-sim
    assert (policy.mode, policy.rest_region) == (relax["mode"], float(relax["rest_region"]))
    assert relax["mode"] in ("fixed", "rest") and 0 < float(relax["rest_region"]) <= 1

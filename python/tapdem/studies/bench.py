"""``tapdem bench``: particle-steps per second on a settled thesis bed, at rest and during a tap.

The bed is the thesis scene (3456 spheres, d = 2 cm, 12 d x 12 d, periodic walls, p = 40) started
on a jittered lattice and settled under gravity; it is cached in ``~/.cache/tapdem`` (positions
only: the contact histories rebuild within the warm-up steps). Every figure is a median of
``repeats`` timed runs.

``taps_per_hour_default`` times one tap cycle of the shipped thesis input (``DEFAULT_INPUT``) as
``tapdem run`` would tap it without options (:func:`default_protocol`): the scene as the file
gives it (its p, tpour, Gamma, direction, MSD and every other parameter) and the default
``RunOptions`` (its ``RelaxPolicy``), so a knob made default in that file or in ``RelaxPolicy``
moves the figure with it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..scene import THESIS_KNOBS, Scene
from ..simulation import ALL_AT_REST, THESIS_RELAX, RelaxPolicy, Simulation, check_threads

__all__ = ["run_bench", "settled_bed", "machine_info", "rest_fractions", "rest_fractions_table", "default_protocol",
           "DEFAULT_INPUT"]

#: the shipped thesis input whose default protocol ``taps_per_hour_default`` times (relative to
#: the repository root, where ``make bench`` runs)
DEFAULT_INPUT = os.path.join("inputs", "ch4_periodic.in")
#: the bench bed: the thesis bed at the thesis's time step (p = 40), so that ``taps_per_hour``, the
#: rates at rest and in a tap and the LAMMPS comparison keep their meaning whatever ``Scene()``'s
#: default p is; ``taps_per_hour_default`` times the shipped file as it is
BENCH_BED = Scene(**THESIS_KNOBS)


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tapdem"


#: scene parameters of ``tapdem bench --set`` that change the bed itself: the bench settles its bed
#: with them (the other overrides are knobs, timed on the default's settled bed)
SETTLE_WITH = frozenset({"lateral_walls", "n_particles", "radius"})


def settled_bed(scene: Scene, settle_time: float = 0.6, log=print) -> np.ndarray:
    """Positions of the scene's spheres after a lattice start settled for ``settle_time`` s."""
    key = hashlib.sha256((scene.to_namelist_text() + f"{settle_time!r}").encode()).hexdigest()[:16]
    path = _cache_dir() / f"settled-{scene.total_particles}-{key}.npy"
    if path.exists():
        return np.load(path)
    log(f"settling a {scene.total_particles}-sphere bed for {settle_time} s (cached in {path}) ...")
    sim = Simulation.on_lattice(scene)
    t0 = time.perf_counter()
    sim.step(int(round(settle_time / sim.dt)))
    log(f"  settled in {time.perf_counter() - t0:.1f} s, kinetic energy {sim.kinetic_energy:.3e} J")
    pos = sim.positions
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, pos)
    return pos


def default_protocol(path=DEFAULT_INPUT):
    """(Scene, RunOptions) of ``tapdem run PATH`` without options: the scene file as shipped and
    the default run options (whose ``relax`` is the default :class:`RelaxPolicy`)."""
    from ..errors import InputError
    from ..experiment import RunOptions

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"--input: {path}: no such scene file (run tapdem bench from the repository root, "
                         "or give --input PATH)")
    return Scene.from_namelist(path), RunOptions()


def _default_scene(path, bed: Scene):
    """:func:`default_protocol` of ``path``, refused unless it is a scene of the bench bed ``bed``."""
    from ..errors import InputError

    scene, options = default_protocol(path)
    if scene.total_particles != bed.total_particles or tuple(scene.box) != tuple(bed.box):
        raise InputError(f"--input: {path}: {scene.total_particles} spheres in a {scene.box} box, but the bench "
                         f"bed has {bed.total_particles} in {bed.box}; give a scene of the bench bed")
    return scene, options


def _default_tap(bed: Scene, arrays: dict, meta: dict, state, path, threads: int, log) -> dict:
    """One tap cycle of ``path``'s default protocol from the bench's checkpoint ``(arrays, meta)``
    of the bed ``bed``, whose (positions, velocities, spins) are ``state``.

    Restored bit for bit from that checkpoint when the file's scene is the bench bed's but for the
    fields of the tap protocol; with another time step (another p) or another field (say the
    walls) the checkpoint does not fit, and the cycle starts from the same positions, velocities
    and spins with the contact histories rebuilt."""
    from ..simulation import scene_changes

    scene, options = _default_scene(path, bed)
    changed = scene_changes(bed, scene)
    if not changed:
        start = "checkpoint"
        run = Simulation.restore(scene, arrays, meta, threads=threads)
    else:
        why = "time step" if scene.dt != bed.dt else f"scene: {', '.join(changed)}"
        start = f"positions, velocities and spins (contact histories rebuilt: another {why})"
        run = Simulation(scene, *state, threads=threads)
    t0 = time.perf_counter()
    rec = run.tap(direction=options.direction, gamma=options.gamma, relax=options.relax)
    seconds = time.perf_counter() - t0
    run.close()
    log(f"the shipped {path} as it is (p = {scene.steps_per_collision}, relax {options.relax.mode}, "
        f"rest_region {options.relax.rest_region:g}): {rec.steps} steps, relaxed {rec.relax_time:.3f} s, "
        f"{seconds:.1f} s = {3600.0 / seconds:.0f} taps per hour")
    return {"taps_per_hour_default": 3600.0 / seconds, "tap_cycle_default_seconds": seconds,
            "tap_cycle_default_steps": int(rec.steps), "tap_cycle_default_relax_time": rec.relax_time,
            "tap_cycle_default_reached_rest": bool(rec.at_rest),
            "default_protocol": {"input": os.fspath(path), "steps_per_collision": scene.steps_per_collision,
                                 "dt": scene.dt, "relaxation_time": scene.relaxation_time, "gamma": scene.gamma,
                                 "direction": scene.tap_direction, "msd": bool(scene.msd),
                                 "relax": dataclasses.asdict(options.relax), "start": start}}


def machine_info() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    from .. import __version__, build_info

    return {
        "cpu": cpu,
        "build": f"{build_info()['fortran_compiler']}, -march={build_info()['march'] or '(compiler default)'}",
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "tapdem": __version__,
        "commit": commit or "unknown",
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def run_bench(repeats: int = 5, rest_steps: int = 2000, full_cycle: bool = True, log=print,
              threads=(1,), default_input=DEFAULT_INPUT, bed: Scene | None = None,
              overrides: dict | None = None) -> dict:
    """Measure and return the figures (particle-steps per second, taps per hour).

    ``default_input``: the scene file whose default protocol ``taps_per_hour_default`` times
    (:func:`default_protocol`), from the state of the bench's other relaxed taps. ``bed``: the
    bench bed (default :data:`BENCH_BED`, the thesis bed at p = 40; a small one for tests).

    ``threads``: the core's OpenMP thread counts. With several, each timed run at rest and
    during a tap is made at every count in turn (interleaved on the same bed, so that the
    machine's load changes hit all counts alike); the result has the medians per count and their
    ratios to the first count's. The headline rates and the tap cycles are those of the first count.

    ``overrides``: scene parameters (``tapdem bench --set``) of the timed runs. A knob is timed on
    the same settled bed as the default: the bed is settled without it. A parameter of the bed
    itself (:data:`SETTLE_WITH`: the lateral walls, the number and size of the spheres) is settled
    with, since the bed of another such scene is not at rest (periodic-settled spheres straddle
    the place of a solid wall).
    """
    threads = [check_threads(t) for t in threads] or [1]
    scene = BENCH_BED if bed is None else bed
    if full_cycle:
        _default_scene(default_input, scene)  # a missing or mismatched file is refused before any timing
    bed_overrides = {k: v for k, v in (overrides or {}).items() if k in SETTLE_WITH}
    if bed_overrides:
        log(f"the bed settled with {', '.join(f'{k} = {v}' for k, v in bed_overrides.items())} (--set)")
    pos = settled_bed(scene.replace(**bed_overrides), log=log)
    n = len(pos)
    scene = scene.replace(**(overrides or {}))
    sim = Simulation(scene, pos, threads=threads[0])
    sim.step(3000)  # warm-up: contacts reload and the bed comes back to rest
    rest = {t: [] for t in threads}
    for _ in range(repeats):
        for t in threads:
            sim.set_threads(t)
            t0 = time.perf_counter()
            sim.step(rest_steps)
            rest[t].append(n * rest_steps / (time.perf_counter() - t0))
    for t in threads:
        log(f"at rest, {t} thread(s): median {statistics.median(rest[t]):.3e} particle-steps/s over {repeats} runs")

    tap_steps = int(round(scene.tap_duration / sim.dt))
    tap = {t: [] for t in threads}
    for _ in range(repeats):
        for t in threads:
            sim.set_threads(t)
            sim.start_tap("vertical")
            t0 = time.perf_counter()
            sim.step(tap_steps)
            tap[t].append(n * tap_steps / (time.perf_counter() - t0))
            sim.step(int(0.1 / sim.dt))  # untimed: let the bed fall back
    for t in threads:
        log(f"during a tap, {t} thread(s): median {statistics.median(tap[t]):.3e} particle-steps/s over "
            f"{repeats} runs")
    sim.set_threads(threads[0])

    cycle_steps = int(np.ceil((scene.tap_duration + scene.relaxation_time) / sim.dt))
    t1 = threads[0]
    result = {
        "particles": n,
        "dt": sim.dt,
        "repeats": repeats,
        "threads": threads,
        "rest_particle_steps_per_s": statistics.median(rest[t1]),
        "rest_runs": rest[t1],
        "tap_particle_steps_per_s": statistics.median(tap[t1]),
        "tap_runs": tap[t1],
        "tap_cycle_steps": cycle_steps,
    }
    if len(threads) > 1:
        for kind, runs in (("rest", rest), ("tap", tap)):
            result[f"{kind}_particle_steps_per_s_by_threads"] = {str(t): statistics.median(runs[t]) for t in threads}
            result[f"{kind}_runs_by_threads"] = {str(t): runs[t] for t in threads}
            result[f"{kind}_speedup_by_threads"] = {
                str(t): statistics.median(runs[t]) / statistics.median(runs[t1]) for t in threads}
            log(f"{kind}: " + ", ".join(f"{t} threads / {t1} = {result[f'{kind}_speedup_by_threads'][str(t)]:.2f}"
                                       for t in threads[1:]))
    if full_cycle:
        sim.step(int(0.3 / sim.dt))
        sim.start_tap("vertical")
        t0 = time.perf_counter()
        sim.step(cycle_steps)
        seconds = time.perf_counter() - t0
        result["tap_cycle_seconds"] = seconds
        result["taps_per_hour"] = 3600.0 / seconds
        log(f"one thesis tap cycle ({cycle_steps} steps, fixed tpour): {seconds:.1f} s = "
            f"{3600.0 / seconds:.0f} taps per hour")
        # the next tap relaxed until rest (tpour the bound), rest and fault checks included; then
        # the same tap, from the same state, relaxed until the bulk is at rest (rest_region = 0.8)
        sim.step(int(0.3 / sim.dt))
        arrays, meta = sim.checkpoint()
        state = (sim.positions, sim.velocities, sim.angular_velocities)
        for key, what, policy in (("rest", "the next tap relaxed until rest", ALL_AT_REST),
                                  ("bulk_rest", "the same tap relaxed until the bulk is at rest (rest_region = 0.8)",
                                   RelaxPolicy(mode="rest", rest_region=0.8))):
            sim = Simulation.restore(scene, arrays, meta, threads=t1)
            t0 = time.perf_counter()
            rec = sim.tap(relax=policy)
            seconds = time.perf_counter() - t0
            result[f"tap_cycle_{key}_seconds"] = seconds
            result[f"tap_cycle_{key}_relax_time"] = rec.relax_time
            result[f"tap_cycle_{key}_reached_rest"] = bool(rec.at_rest)
            result[f"taps_per_hour_until_{key}"] = 3600.0 / seconds
            log(f"{what}: after {rec.relax_time:.3f} s ({'at rest' if rec.at_rest else 'not at rest within tpour'}), "
                f"{rec.steps} steps, {seconds:.1f} s = {3600.0 / seconds:.0f} taps per hour")
        # the same tap, from the same state, as the shipped input taps it by default
        result.update(_default_tap(scene, arrays, meta, state, default_input, t1, log))
    else:
        result["taps_per_hour"] = None
        result["taps_per_hour_until_rest"] = None
        result["taps_per_hour_until_bulk_rest"] = None
        result["taps_per_hour_default"] = None
    result["machine"] = machine_info()
    sim.close()
    return result


def rest_fractions(scene: Scene | None = None, arrays: dict | None = None, meta: dict | None = None, *,
                   thresholds=(1e-3, 1e-2, 1e-1), interval: float = 0.01, threads: int = 1, log=print) -> dict:
    """Which share of one tap cycle's particle-steps goes to spheres already at rest: the most
    that deactivating resting spheres could skip (docs/performance.md, "Deactivation of resting spheres").

    From a settled bed restored from a checkpoint ``(arrays, meta)`` of ``scene`` (by default the
    bench bed: the cached settled thesis bed after 3000 steps), one tap cycle of the scene is run
    (its Gamma and direction, the fixed tpour) in chunks of ``interval`` seconds. Before the tap
    and after each chunk, for each threshold c, a sphere of radius R and diameter d counts as at
    rest when its speed is below c sqrt(|g| d) and its spin below c sqrt(|g| d) / R (full-step
    velocities). Returned, per threshold (keys ``str(c)``):

    - ``at_rest``: the fraction of spheres at rest at each sample time (``times``, from the tap's
      start);
    - ``slow``: the fraction whose speed alone is below the bound;
    - ``at_rest_to_the_end``: the fraction at rest at that sample and at every later one of the
      cycle (what a deactivation could have skipped from there on, at best);
    - ``share``, ``share_to_the_end``: the same fractions weighted by the steps of the chunk that
      ends at each sample: the share of the cycle's particle-steps spent on such spheres.
    """
    if scene is None:
        scene = BENCH_BED
        sim = Simulation(scene, settled_bed(scene, log=log), threads=threads)
        sim.step(3000)
        arrays, meta = sim.checkpoint()
        sim.close()
    elif arrays is None or meta is None:
        raise ValueError("rest_fractions: a scene needs its checkpoint (arrays, meta)")
    sim = Simulation.restore(scene, arrays, meta, threads=threads)
    chunk = max(1, int(round(interval / sim.dt)))
    g = scene.g
    rad = sim.radii
    v_scale = np.sqrt(g * 2.0 * rad)
    w_scale = v_scale / rad
    keys = [str(c) for c in thresholds]

    def sample():
        speed = np.linalg.norm(sim.velocities, axis=1)
        spin = np.linalg.norm(sim.angular_velocities, axis=1)
        return ({k: (speed < c * v_scale) & (spin < c * w_scale) for k, c in zip(keys, thresholds)},
                {k: float(np.mean(speed < c * v_scale)) for k, c in zip(keys, thresholds)})

    times, weights, rest, slow = [], [], {k: [] for k in keys}, {k: [] for k in keys}
    t0, steps0 = sim.time, sim.step_count

    def record(w):
        mask, sl = sample()
        times.append(sim.time - t0)
        weights.append(w)
        for k in keys:
            rest[k].append(mask[k])
            slow[k].append(sl[k])

    record(0)
    sim.begin_tap(relax=THESIS_RELAX)
    done = False
    while not done:
        before = sim.step_count
        done = sim.advance(chunk)
        record(sim.step_count - before)
    rec = sim.finish()
    dt, steps = sim.dt, sim.step_count - steps0
    sim.close()
    w = np.asarray(weights, dtype=float)
    out = {"particles": int(len(rad)), "dt": dt, "interval": chunk * dt, "steps": steps,
           "gamma": scene.gamma, "relax_time": rec.relax_time, "thresholds": list(thresholds),
           "times": times, "at_rest": {}, "slow": {}, "at_rest_to_the_end": {}, "share": {}, "share_to_the_end": {}}
    for k in keys:
        m = np.asarray(rest[k])                              # (samples, spheres)
        to_end = np.flip(np.logical_and.accumulate(np.flip(m, axis=0), axis=0), axis=0)
        frac, frac_end = m.mean(axis=1), to_end.mean(axis=1)
        out["at_rest"][k] = frac.tolist()
        out["slow"][k] = slow[k]
        out["at_rest_to_the_end"][k] = frac_end.tolist()
        out["share"][k] = float((frac * w).sum() / w.sum())
        out["share_to_the_end"][k] = float((frac_end * w).sum() / w.sum())
        log(f"c = {k}: {out['share'][k]:.3f} of the cycle's particle-steps on spheres at rest, "
            f"{out['share_to_the_end'][k]:.3f} on spheres at rest until the cycle's end")
    return out


def rest_fractions_table(result: dict, every: int = 5) -> str:
    """A markdown table of :func:`rest_fractions`: every ``every``-th sample, and the shares."""
    keys = [str(c) for c in result["thresholds"]]
    head = "| t [s] | " + " | ".join(f"at rest, c = {k} (to the end)" for k in keys) + " |"
    lines = [head, "| --- |" + " --- |" * len(keys)]
    n = len(result["times"])
    for i in sorted(set(range(0, n, every)) | {n - 1}):
        lines.append(f"| {result['times'][i]:.3f} | " + " | ".join(
            f"{result['at_rest'][k][i]:.3f} ({result['at_rest_to_the_end'][k][i]:.3f})" for k in keys) + " |")
    lines.append("| share of the particle-steps | " + " | ".join(
        f"{result['share'][k]:.3f} ({result['share_to_the_end'][k]:.3f})" for k in keys) + " |")
    return "\n".join(lines)


LAMMPS_INPUT = """# the settled tapdem bench bed in LAMMPS (written by tapdem bench --compare-lammps)
units si
atom_style sphere
boundary p f p
newton off
comm_modify vel yes
read_data {data}
pair_style gran/hooke/history {kn} {kt} {gn} {gt} {mu} 1
pair_coeff * *
neighbor {skin} bin
neigh_modify delay 0 every 1 check yes
fix integrate all nve/sphere
fix gravity all gravity 9.81 vector 0 -1 0
fix floor all wall/gran hooke/history {knb} {ktb} {gnb} {gtb} {mub} 1 yplane 0.0 NULL {wiggle}
timestep {dt}
thermo 0
run {warm}
run {steps}
"""


#: one thesis tap cycle in LAMMPS: the floor still during the warm-up, then the half-sine tap
#: (LAMMPS's wiggle, y = A sin(2 pi (t - t0) / T) from the moment the fix is made, for half a period:
#: up and back to 0), then a still floor for the rest of the cycle; timed: the last two runs
LAMMPS_CYCLE_RUNS = """run {warm}
unfix floor
fix floor all wall/gran hooke/history {knb} {ktb} {gnb} {gtb} {mub} 1 yplane 0.0 NULL {tap_wiggle}
run {tap_steps}
unfix floor
fix floor all wall/gran hooke/history {knb} {ktb} {gnb} {gtb} {mub} 1 yplane 0.0 NULL
run {relax_steps}
"""


def _lammps_damping(e: float, k: float, meff: float) -> float:
    """gamma_n of LAMMPS's Hooke law (force k delta - meff gamma_n v_n) that gives restitution e."""
    import math

    return -2.0 * math.log(e) * math.sqrt(k / meff) / math.sqrt(math.pi**2 + math.log(e) ** 2)


def _lammps_script(pos: np.ndarray, scene: Scene, workdir: Path, wiggle: bool, runs: str | None, steps: dict) -> Path:
    """Write the bed as a LAMMPS data file and the input script; ``runs`` replaces the two runs of
    :data:`LAMMPS_INPUT` (None: keep them), formatted with ``steps`` and the contact parameters."""
    n = len(pos)
    r = scene.radius
    m = scene.mass()
    lines = ["tapdem bed", "", f"{n} atoms", "1 atom types", "",
             f"0 {scene.box[0]} xlo xhi", f"0 {scene.box[1]} ylo yhi", f"0 {scene.box[2]} zlo zhi", "", "Atoms # sphere", ""]
    lines += [f"{i + 1} 1 {2 * r} {scene.density} {x:.12g} {y:.12g} {z:.12g}" for i, (x, y, z) in enumerate(pos)]
    data = workdir / "bed.data"
    data.write_text("\n".join(lines) + "\n")
    kn, knb = scene.normal_stiffness, scene.wall_normal_stiffness
    wig = f"wiggle y {scene.tap_amplitude} {1.0 / scene.tap_frequency}"
    values = dict(data=data, kn=kn, kt=2.0 / 7.0 * kn, gn=_lammps_damping(scene.restitution, kn, m / 2), gt=0.0,
                  mu=scene.friction, knb=knb, ktb=2.0 / 7.0 * knb, gnb=_lammps_damping(scene.wall_restitution, knb, m),
                  gtb=0.0, mub=scene.wall_friction, skin=0.1 * 2 * r, dt=scene.dt, warm=2000,
                  wiggle=wig if wiggle else "", tap_wiggle=wig, **steps)
    template = LAMMPS_INPUT
    if runs is not None:
        head, _ = template.split("run {warm}", 1)
        template = head + runs
    script = workdir / "in.bed"
    script.write_text(template.format(**values))
    return script


def _run_lmp(script: Path, workdir: Path, lmp: str, timed: int) -> tuple[float, int, int]:
    """(seconds, steps, atoms) of the last ``timed`` runs of LAMMPS's log (one process)."""
    import re

    proc = subprocess.run([lmp, "-in", str(script), "-log", str(workdir / "log.lammps"), "-screen", "none"],
                          capture_output=True, text=True, cwd=workdir, env=dict(os.environ, OMP_NUM_THREADS="1"))
    log = (workdir / "log.lammps").read_text() if (workdir / "log.lammps").exists() else proc.stdout
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on 1 procs for (\d+) steps with (\d+) atoms", log)
    if proc.returncode != 0 or len(loops) < timed + 1:
        raise RuntimeError(f"LAMMPS failed (exit {proc.returncode}): {proc.stderr.strip()[-400:]}")
    last = loops[-timed:]
    return sum(float(x[0]) for x in last), sum(int(x[1]) for x in last), int(last[-1][2])


def run_lammps(pos: np.ndarray, scene: Scene, steps: int, tap: bool, workdir: Path, lmp: str = "lmp") -> float:
    """Particle-steps per second of LAMMPS (gran/hooke/history, a floor wall/gran, skin 0.1 d, one
    process) on the same bed, at rest or with the floor oscillating at the tap's amplitude."""
    script = _lammps_script(pos, scene, workdir, tap, None, {"steps": steps})
    seconds, nsteps, natoms = _run_lmp(script, workdir, lmp, 1)
    return natoms * nsteps / seconds


def run_lammps_cycle(pos: np.ndarray, scene: Scene, workdir: Path, cycle: int, lmp: str = "lmp") -> tuple[float, int]:
    """(seconds, steps) of one whole thesis tap cycle in LAMMPS on the same bed, fixed tpour: the
    tap's ``round(tap_duration / dt)`` steps with the floor moving as a half-sine, then the still
    floor to ``cycle`` steps in all (tapdem's fixed cycle, :func:`run_bench`'s ``tap_cycle_steps``)."""
    tap_steps = int(round(scene.tap_duration / scene.dt))
    script = _lammps_script(pos, scene, workdir, False, LAMMPS_CYCLE_RUNS,
                            {"tap_steps": tap_steps, "relax_steps": cycle - tap_steps})
    seconds, nsteps, _ = _run_lmp(script, workdir, lmp, 2)
    return seconds, nsteps


def compare_lammps(result: dict, repeats: int, log=print) -> dict:
    """Run the bench bed in LAMMPS (if `lmp` is installed) and add its figures and the ratios."""
    import shutil
    import tempfile

    lmp = shutil.which("lmp") or shutil.which("lmp_serial")
    if lmp is None:
        raise RuntimeError("--compare-lammps: no LAMMPS executable (lmp) on PATH; install it with "
                           "apt-get install lammps")
    scene = BENCH_BED
    pos = settled_bed(scene, log=log)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind, tap, steps in (("rest", False, 2000), ("tap", True, int(round(scene.tap_duration / scene.dt)))):
            runs = [run_lammps(pos, scene, steps, tap, Path(tmp), lmp) for _ in range(repeats)]
            out[f"lammps_{kind}_particle_steps_per_s"] = statistics.median(runs)
            out[f"lammps_{kind}_runs"] = runs
            out[f"{kind}_ratio_to_lammps"] = result[f"{kind}_particle_steps_per_s"] / statistics.median(runs)
            log(f"LAMMPS {kind}: median {statistics.median(runs):.3e} particle-steps/s; tapdem/LAMMPS = "
                f"{out[f'{kind}_ratio_to_lammps']:.2f}")
        if result.get("tap_cycle_seconds"):  # tapdem timed its fixed cycle: LAMMPS's same cycle, one run too
            seconds, steps = run_lammps_cycle(pos, scene, Path(tmp), result["tap_cycle_steps"], lmp)
            out["lammps_tap_cycle_seconds"] = seconds
            out["lammps_tap_cycle_steps"] = steps
            out["lammps_taps_per_hour"] = 3600.0 / seconds
            out["cycle_ratio_to_lammps"] = seconds / result["tap_cycle_seconds"]
            log(f"LAMMPS one thesis tap cycle ({steps} steps, fixed tpour): {seconds:.1f} s = "
                f"{3600.0 / seconds:.0f} taps per hour; tapdem/LAMMPS = {out['cycle_ratio_to_lammps']:.2f}")
    return out


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def run_scaling(sizes=(1000, 10000, 100000, 1000000), steps: int = 20, log=print, sort: bool = False) -> list[dict]:
    """Cost per particle-step and memory per particle against the number of spheres.

    The bed is an FCC packing of the thesis spheres compressed so that every sphere overlaps its
    12 neighbours by 1e-4 R, in a periodic box as wide as needed (about 6 layers high), with
    gravity and friction: the thesis contact law on 12 contacts per sphere (a poured bed has
    about 5), timed over `steps` steps after 20 untimed ones (CPU time of this process).
    ``sort``: each size is run four times, one after the other: the bed in lattice order (which
    is close to a spatial order already) and in a random order (seeded: a bed whose order has
    decayed over many taps), each without and then with spatial sorting (Simulation's ``sort``).
    These rows carry ``order`` ("lattice" or "shuffled") and ``sort``; a sorted row also carries
    ``ratio_to_unsorted``, its ns per contact-step over that of the unsorted run of the same
    order just before it.
    """
    from ..analysis.lattices import lattice

    out = []
    r = Scene().radius
    for n_target in sizes:
        a = 2.0 * r * np.sqrt(2.0) * (1.0 - 1e-4 / 2.0)   # nearest neighbours at 2R (1 - 5e-5)
        layers = 3                                          # FCC cells in y: 6 layers of spheres
        side = max(2, int(round(np.sqrt(n_target / (4 * layers)))))
        pos, box = lattice("fcc", (side, layers, side), a, offset=(0.0, r, 0.0))
        n = len(pos)
        scene = BENCH_BED.replace(n_particles=n, box=(float(box[0]), 1.0, float(box[2])))
        unsorted = None
        runs = [("lattice", False)]
        if sort:
            runs = [("lattice", False), ("lattice", True), ("shuffled", False), ("shuffled", True)]
        for order, sorted_ in runs:
            start = pos if order == "lattice" else pos[np.random.default_rng(1).permutation(n)]
            rss0 = _rss_mb()
            sim = Simulation(scene, start, sort=sorted_)
            sim.step(20)
            t0 = time.process_time()
            sim.step(steps)
            cpu = time.process_time() - t0
            sc = sim.scalars()
            rss = _rss_mb() - rss0
            contacts = sc["particle_contacts"] + sc["wall_contacts"]
            row = {"particles": n, "particle_steps_per_cpu_s": n * steps / cpu,
                   "ns_per_contact_step": cpu / steps / contacts * 1e9,
                   "contacts_per_sphere": 2 * sc["particle_contacts"] / n,
                   "table_pairs_per_sphere": sc["table_pairs"] / n, "mb_per_1000_spheres": 1000 * rss / n}
            ratio = ""
            label = ""
            if sort:
                row["order"], row["sort"] = order, sorted_
                if sorted_:
                    row["ratio_to_unsorted"] = row["ns_per_contact_step"] / unsorted["ns_per_contact_step"]
                    ratio = f", {row['ratio_to_unsorted']:.3f} of unsorted"
                unsorted = row
                label = f", {order} order{', sorted' if sorted_ else ''}"
            log(f"{n:>8d} spheres{label}: {row['particle_steps_per_cpu_s']:.3e} particle-steps "
                f"per CPU-second, {row['ns_per_contact_step']:.0f} ns per contact-step{ratio}, "
                f"{row['mb_per_1000_spheres']:.2f} MB per 1000 spheres")
            out.append(row)
            sim.close()
    return out


#: the section of docs/performance.md that holds the records, its last section
RECORDS_HEADING = "## Records"


def write_record(result: dict, path: str | os.PathLike, command: str) -> None:
    """Append one dated record of a benchmark run to the "Records" section of docs/performance.md,
    the page's last section (a file without that section gets it first, at its end)."""
    m = result["machine"]
    threads = result.get("threads", [1])
    lines = [
        "",
        f"### {m['date']} — tapdem {m['tapdem']} (commit {m['commit']})",
        "",
        f"- machine: {m['cpu']}, {m['cores']} cores; {m['platform']}; Python {m['python']}",
        *([f"- build: {m['build']}"] if m.get("build") else []),
        f"- command: `{command}`",
        f"- bed: {result['particles']} spheres settled, dt = {result['dt']:.4e} s, median of {result['repeats']} runs",
        f"- threads: {', '.join(map(str, threads))} (the tap cycles: {threads[0]})",
        *([f"- bench bed with: {', '.join(f'{k} = {v}' for k, v in result['overrides'].items())} (`--set`; "
           "the default-protocol cycle keeps its file's values)"] if result.get("overrides") else []),
        "",
        "| quantity | median | runs |",
        "| --- | --- | --- |",
    ]
    for kind, what in (("rest", "at rest"), ("tap", "during a tap")):
        if len(threads) == 1:
            lines.append(f"| particle-steps/s {what} | {result[f'{kind}_particle_steps_per_s']:.3e} | "
                         + ", ".join(f"{x:.3e}" for x in result[f"{kind}_runs"]) + " |")
            continue
        for t in threads:
            ratio = "" if t == threads[0] else (
                f" ({t} / {threads[0]} threads = {result[f'{kind}_speedup_by_threads'][str(t)]:.2f})")
            lines.append(f"| particle-steps/s {what}, {t} thread(s) | "
                         f"{result[f'{kind}_particle_steps_per_s_by_threads'][str(t)]:.3e}{ratio} | "
                         + ", ".join(f"{x:.3e}" for x in result[f"{kind}_runs_by_threads"][str(t)]) + " |")
    if result.get("lammps_rest_particle_steps_per_s"):
        for kind in ("rest", "tap"):
            lines.append(
                f"| LAMMPS {kind} (gran/hooke/history, wall/gran floor, skin 0.1 d) | "
                f"{result[f'lammps_{kind}_particle_steps_per_s']:.3e} (tapdem/LAMMPS = "
                f"{result[f'{kind}_ratio_to_lammps']:.2f}) | "
                + ", ".join(f"{x:.3e}" for x in result[f"lammps_{kind}_runs"]) + " |")
    if result.get("taps_per_hour"):
        lines.append(
            f"| one tap cycle ({result['tap_cycle_steps']} steps) | {result['tap_cycle_seconds']:.1f} s "
            f"= {result['taps_per_hour']:.0f} taps/hour | 1 run |"
        )
    if result.get("lammps_tap_cycle_seconds"):
        lines.append(
            f"| LAMMPS one tap cycle ({result['lammps_tap_cycle_steps']} steps: the half-sine floor, then still) | "
            f"{result['lammps_tap_cycle_seconds']:.1f} s = {result['lammps_taps_per_hour']:.0f} taps/hour "
            f"(tapdem/LAMMPS = {result['cycle_ratio_to_lammps']:.2f}) | 1 run |"
        )
    if result.get("taps_per_hour_until_rest"):
        reached = "at rest" if result["tap_cycle_rest_reached_rest"] else "rest not reached"
        lines.append(
            f"| the next tap relaxed until rest ({reached} after {result['tap_cycle_rest_relax_time']:.3f} s) | "
            f"{result['tap_cycle_rest_seconds']:.1f} s = {result['taps_per_hour_until_rest']:.0f} taps/hour | 1 run |"
        )
    if result.get("taps_per_hour_until_bulk_rest"):
        reached = "at rest" if result["tap_cycle_bulk_rest_reached_rest"] else "rest not reached"
        lines.append(
            f"| that tap relaxed until the bulk is at rest, rest_region = 0.8 ({reached} after "
            f"{result['tap_cycle_bulk_rest_relax_time']:.3f} s) | {result['tap_cycle_bulk_rest_seconds']:.1f} s = "
            f"{result['taps_per_hour_until_bulk_rest']:.0f} taps/hour | 1 run |"
        )
    if result.get("taps_per_hour_default"):
        dp = result["default_protocol"]
        reached = "at rest" if result["tap_cycle_default_reached_rest"] else "rest not reached"
        lines.append(
            f"| **taps_per_hour_default**: that tap as `{dp['input']}` taps it by default (p = "
            f"{dp['steps_per_collision']}, relax {dp['relax']['mode']}"
            + (f", rest_region {dp['relax']['rest_region']:g}" if dp['relax']['mode'] == "rest" else "")
            + f"; {result['tap_cycle_default_steps']} steps, {reached} after "
            f"{result['tap_cycle_default_relax_time']:.3f} s"
            + ("" if dp.get("start", "checkpoint") == "checkpoint" else
               "; from the same positions, velocities and spins, the contact histories rebuilt: another "
               + (dp["start"].split("rebuilt: another ", 1)[1].rstrip(")") if "rebuilt: another " in dp["start"]
                  else "time step"))
            + f") | {result['tap_cycle_default_seconds']:.1f} s = "
            f"{result['taps_per_hour_default']:.0f} taps/hour | 1 run |"
        )
    text = "\n".join(lines) + "\n"
    p = Path(path)
    if not p.exists():
        p.write_text(f"# Performance\n\n{RECORDS_HEADING}\n\nRecords appended by `tapdem bench --write`.\n")
    headings = [line for line in p.read_text(encoding="utf-8").splitlines() if line.startswith("## ")]
    if not headings or headings[-1].strip() != RECORDS_HEADING:
        text = f"\n{RECORDS_HEADING}\n" + text
    with open(p, "a", encoding="utf-8") as fh:
        fh.write(text)


def scene_overrides(items) -> dict:
    """``["name=value", ...]`` (``tapdem bench --set``) as Scene fields of the type of their defaults."""
    from ..errors import InputError

    base = Scene()
    fields = {f.name for f in dataclasses.fields(base)}
    out = {}
    for item in items or ():
        name, eq, text = str(item).partition("=")
        name = name.strip()
        if not eq or not name:
            raise InputError(f"--set: {item!r}: give NAME=VALUE, e.g. sleep_speed=0.01")
        if name not in fields:
            raise InputError(f"--set: {name!r} is not a scene parameter (the Python names of docs/inputs.md, "
                             "e.g. sleep_speed, steps_per_collision)")
        default = getattr(base, name)
        try:
            if isinstance(default, bool):
                value = {"true": True, "1": True, "false": False, "0": False}[text.strip().lower()]
            elif isinstance(default, int):
                value = int(text)
            elif isinstance(default, float):
                value = float(text)
            elif isinstance(default, str):
                value = text.strip()
            else:
                raise InputError(f"--set: {name} takes a {type(default).__name__}; set it in a scene file instead")
        except (KeyError, ValueError):
            raise InputError(f"--set: {name}: {text!r} is not a {type(default).__name__}") from None
        out[name] = value
    if out:
        base.replace(**out)  # validated now (an InputError names the parameter), before any timing
    return out


def main(args) -> int:
    if getattr(args, "sort", False) and not getattr(args, "scaling", False):
        print("tapdem bench: --sort is an option of --scaling (the sorted runs interleaved with the unsorted)",
              file=sys.stderr)
        return 2
    if getattr(args, "rest_fractions", False):
        log = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
        threads = (getattr(args, "threads", None) or [1])[0]
        if args.from_run:
            from ..runfile import open_run

            with open_run(args.from_run) as r:
                ck = r.checkpoint()
                scene = r.scene
            if ck is None:
                print(f"tapdem bench: {args.from_run}: the run file has no checkpoint", file=sys.stderr)
                return 2
            _, arrays, meta = ck
            res = rest_fractions(scene, arrays, meta["simulation"], threads=threads, log=log)
        else:
            res = rest_fractions(threads=threads, log=log)
        res["machine"] = machine_info()
        if args.json:
            print(json.dumps(res))
        else:
            print(rest_fractions_table(res))
        return 0
    if getattr(args, "scaling", False):
        rows = run_scaling(log=(lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print,
                           sort=getattr(args, "sort", False))
        if args.json:
            print(json.dumps({"scaling": rows, "machine": machine_info()}))
        return 0
    bed = Scene.from_namelist(args.bed) if getattr(args, "bed", None) else None
    overrides = scene_overrides(getattr(args, "overrides", None))
    if overrides:
        if getattr(args, "compare_lammps", False):
            print("tapdem bench: --set and --compare-lammps: LAMMPS runs its own law; compare the default bed",
                  file=sys.stderr)
            return 2
    result = run_bench(overrides=overrides, repeats=args.repeats, full_cycle=not args.no_cycle,
                       threads=getattr(args, "threads", None) or [1],
                       default_input=getattr(args, "input", None) or DEFAULT_INPUT, bed=bed,
                       log=(lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print)
    if getattr(args, "compare_lammps", False):
        try:
            result.update(compare_lammps(result, args.repeats,
                                         log=(lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print))
        except RuntimeError as exc:
            print(f"tapdem bench: {exc}", file=sys.stderr)
            return 2
    result["overrides"] = dict(overrides)
    if args.json:
        print(json.dumps(result))
    if args.write:
        cmd = "tapdem bench " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "tapdem bench"
        write_record(result, args.write, cmd)
    return 0

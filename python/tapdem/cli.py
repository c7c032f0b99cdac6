"""The ``tapdem`` command: thin over the Python API.

    tapdem run SCENE.in -o RUN.h5 --taps N [--gamma G] [--direction D] [--walls W] [--seed S]
               [--relax fixed|rest | --thesis-protocol] [--snapshot-every K] [--checkpoint-every K] [--msd]
               [--overwrite] [--threads T] [--sort]
    tapdem run --resume RUN.h5 --taps M [--threads T]
    tapdem ensemble SCENE.in --realizations R --taps N --out DIR [--gamma G ...] [--walls W ...]
               [--direction D ...] [--then-gamma G ... --then-taps M] [--ramp START STOP STEP
               --taps-per-step K] [--scheduler tcp://HOST:PORT | --workers K]
    tapdem ensemble --resume DIR  |  tapdem ensemble --stats-only DIR
    tapdem plot RUN.h5|ENSEMBLE_DIR [--out DIR] [--pdf] [--after N]
    tapdem fit RUN.h5|ENSEMBLE_DIR [--laws L,...] [--start-tap N] [--criterion aic|aicc|bic] [--weights sem|ci95] [--json]
    tapdem export RUN.h5 [--out DIR] [--format xyz|vtu|all] [--taps T ...] [--no-wrap]
    tapdem plateaus RUN.h5 [--json]
    tapdem order RUN.h5 [--taps T ...] [--json]
    tapdem reproduce chapter3|chapter4|chapter5|all|census|tube|fig31 [--bed thesis|small] [--keep] [--no-run] ...
    tapdem reproduce keep CHAPTER [CHAPTER ...] [--runs DIR] [--kept DIR] [--no-history] [--no-pages]
    tapdem study accuracy [--out docs/accuracy.md] [--quick]
    tapdem study accuracy --thesis-bed [--knobs K ...] [--realizations R] [--taps N] [--keep] [--no-run]
               [--runs DIR] [--kept DIR] [--scheduler tcp://HOST:PORT | --workers K]
    tapdem probe msd-vs-nu ENSEMBLE CASE_A CASE_B [--nu NU] [--axis x|y|z] [--first TAP]
    tapdem probe scene-msd RUNFILE FIELD VALUE[,VALUE...] [--taps N] [--set FIELD=VALUE ...]
    tapdem probe alternating-msd [ENSEMBLE] [--taps N]
    tapdem probe pour SCENE... [--seeds S...] [--methods column|grow ...] [--rate R] [--grow0 F]
    tapdem probe rest ENSEMBLE...
    tapdem bench [--repeats N] [--json] [--write docs/performance.md] [--threads T ...] [--scaling [--sort]]

Exit status: 0 done; 2 bad input or file; 3 numerical blow-up (the last good checkpoint is kept);
4 some realizations of an ensemble did not finish (each is named; the statistics cover the rest);
128 + signal number after SIGTERM or Ctrl-C (a checkpoint was written first).
"""

from __future__ import annotations

import argparse
import sys
import time

from .errors import InputError, TapdemError

__all__ = ["main"]


def _threads_arg(text: str) -> int:
    """--threads: an integer from 1 to tapdem.simulation.MAX_THREADS."""
    from .simulation import MAX_THREADS, check_threads

    try:
        return check_threads(int(text))
    except (ValueError, TapdemError):
        raise argparse.ArgumentTypeError(f"threads: must be an integer from 1 to {MAX_THREADS}, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    """A comma-separated list of names (--cases); which names are allowed is checked where they are used."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"give one or more comma-separated names, got {text!r}")
    return names


def _ints(text: str) -> tuple[int, ...]:
    """A comma-separated list of integers >= 1 (--seeds)."""
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"give comma-separated integers >= 1, got {text!r}")
    return values


def _field_value(text: str) -> tuple[str, float]:
    """FIELD=VALUE (probe scene-msd's --set): a field name and a number."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set: expected FIELD=VALUE with a number, got {text!r}") from None


def _floats(text: str) -> tuple[float, ...]:
    """A comma-separated list of numbers (probe scene-msd's values)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values:
        raise argparse.ArgumentTypeError(f"give comma-separated numbers, got {text!r}")
    return values


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tapdem", description="DEM simulation of tapped granular beds")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="pour and tap one realization, writing an HDF5 run file",
                       description="Pour a bed from a namelist scene and tap it, writing every tap's "
                                   "observables, snapshots and checkpoints to RUN.h5 (docs/outputs.md).")
    r.add_argument("scene", nargs="?", help="namelist file of the scene (not with --resume)")
    r.add_argument("-o", "--output", metavar="RUN.h5", help="run file to create")
    r.add_argument("--resume", metavar="RUN.h5", help="continue this run file from its last checkpoint")
    r.add_argument("--taps", type=int, required=True, help="taps to run (more taps, with --resume)")
    r.add_argument("--gamma", type=float, help="tap intensity Gamma (overrides the scene)")
    r.add_argument("--direction", choices=("vertical", "horizontal", "alternating"), help="tap direction")
    r.add_argument("--walls", choices=("periodic", "solid", "solid-moving"), help="lateral walls")
    r.add_argument("--seed", type=int, help="seed of the random pour (overrides the scene)")
    r.add_argument("--relax", choices=("fixed", "rest"),
                   help="relaxation after each tap: fixed tpour (the thesis protocol), or until at rest "
                        "(tpour = bound); default RelaxPolicy()'s (docs/protocol.md)")
    r.add_argument("--rest-region", type=float, metavar="F",
                   help="with --relax rest: rest measured over the spheres in the lowest fraction F of the "
                        "fill height (default RelaxPolicy()'s; 1: all; 0.8: the bulk measuring region)")
    r.add_argument("--thesis-protocol", action="store_true",
                   help="the thesis protocol as it was: p = 40 steps per collision (overriding the scene's "
                        "ntcol) and a fixed tpour (tapdem.thesis_protocol; not with --relax, --rest-region)")
    r.add_argument("--snapshot-every", type=int, default=10, metavar="K", help="snapshot every K taps (0: none)")
    r.add_argument("--checkpoint-every", type=int, default=1, metavar="K", help="checkpoint every K taps")
    r.add_argument("--no-voronoi", action="store_true", help="no local (Voronoi) solids fraction on snapshots")
    r.add_argument("--msd", action="store_true", help="accumulate the thesis MSD (as imsd = 1 in the scene)")
    r.add_argument("--overwrite", action="store_true", help="replace an existing run file")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--threads", type=_threads_arg, metavar="T",
                   help="OpenMP threads of the core (default 1; with --resume, default: the run's)")
    r.add_argument("--sort", action="store_true",
                   help="sort the spheres in space at every Verlet-table rebuild (a memory layout for large "
                        "beds; the last bits change; a resume keeps the run's choice)")
    e = sub.add_parser("ensemble", help="realizations x Gamma values x scene variants on Dask, resumable",
                       description="Run R realizations (pour seeds S, S+1, ...) of every case (walls x direction "
                                   "x Gamma, or a Gamma ramp) into DIR, one run file each, on a local Dask "
                                   "cluster or an existing one, and write the ensemble statistics "
                                   "DIR/ensemble.h5 (docs/ensembles.md). Running the same command again "
                                   "skips finished taps and resumes the rest.")
    e.add_argument("scene", nargs="?", help="namelist file of the base scene")
    e.add_argument("--out", metavar="DIR", help="ensemble directory")
    e.add_argument("--resume", metavar="DIR", help="run every case recorded in DIR to its tap count")
    e.add_argument("--stats-only", metavar="DIR", help="only (re)write DIR/ensemble.h5 from the run files")
    e.add_argument("--realizations", type=int, metavar="R", help="realizations per case")
    e.add_argument("--taps", type=int, metavar="N", help="taps per realization (with --ramp: default the whole ramp)")
    e.add_argument("--gamma", type=float, nargs="+", metavar="G", help="constant tap intensities, one case each")
    e.add_argument("--walls", nargs="+", choices=("periodic", "solid", "solid-moving"), help="lateral walls, one case each")
    e.add_argument("--direction", nargs="+", choices=("vertical", "horizontal", "alternating"),
                   help="tap directions, one case each")
    e.add_argument("--then-gamma", type=float, nargs="+", metavar="G", default=(),
                   help="continue each realization after its N taps at each of these Gamma (thesis Chapter 3)")
    e.add_argument("--then-taps", type=int, metavar="M", help="taps of each continuation")
    e.add_argument("--ramp", type=float, nargs=3, metavar=("START", "STOP", "STEP"),
                   help="Gamma ramp from START to STOP and back (Nowak et al.), instead of --gamma")
    e.add_argument("--taps-per-step", type=int, metavar="K", help="taps at each Gamma of the ramp")
    e.add_argument("--ramp-up-only", action="store_true", help="ramp from START to STOP only")
    e.add_argument("--seed", type=int, help="pour seed of the first realization (default: the scene's)")
    e.add_argument("--relax", choices=("fixed", "rest"),
                   help="relaxation after each tap (default RelaxPolicy()'s; fixed: the thesis protocol)")
    e.add_argument("--rest-region", type=float, metavar="F",
                   help="with --relax rest: rest measured over the lowest fraction F of the fill height "
                        "(default RelaxPolicy()'s)")
    e.add_argument("--thesis-protocol", action="store_true",
                   help="the thesis protocol as it was: p = 40 steps per collision (overriding the scene's "
                        "ntcol) and a fixed tpour (tapdem.thesis_protocol; not with --relax, --rest-region)")
    e.add_argument("--snapshot-every", type=int, default=10, metavar="K", help="snapshot every K taps (0: none)")
    e.add_argument("--no-voronoi", action="store_true", help="no local (Voronoi) solids fraction on snapshots")
    e.add_argument("--msd", action="store_true", help="accumulate the thesis MSD (as imsd = 1 in the scene)")
    e.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler's workers")
    e.add_argument("--workers", type=int, metavar="K", help="worker processes of the local cluster (default: cores)")
    e.add_argument("--progress-every", type=float, metavar="SECONDS",
                   help="seconds between progress lines (default 1 on a terminal, 30 otherwise)")
    e.add_argument("--no-progress", action="store_true", help="no progress lines")
    rp = sub.add_parser("reproduce", help="run a thesis chapter's ensemble and write its page in docs/reproduce",
                        description="Run the ensemble of a thesis chapter (Ching 2014, Chapters 3-5), skipping "
                                    "finished realizations and resuming kept ones, and write its page: "
                                    "docs/reproduce/<chapter>.md (the thesis bed) or docs/reproduce/small/ "
                                    "(the small bed), with figures and one table of the thesis's numbers "
                                    "against tapdem's, each with a verdict (docs/reproduce/README.md).")
    rp.add_argument("chapter", nargs="+", metavar="CHAPTER",
                    choices=("chapter3", "chapter4", "chapter5", "all", "census", "keep", "tube", "fig31"),
                    help="a chapter (chapter3, chapter4, chapter5), all three, census: docs/reproduce/census.md, "
                         "every claim of Chapters 3-6 with the pages' verdicts, from the kept ensembles (runs "
                         "nothing), or keep CHAPTER [CHAPTER ...]: keep the working thesis-bed runs copied into "
                         "--runs (the step that ends a session): each chapter's working manifest made whole, its "
                         "shared cases seeded from the other chapters' kept runs, then --no-run --keep; in the "
                         "order given, the chapter that owns a shared case first (keep chapter4 chapter5 chapter3); or "
                         "tube: tapdem beside the tube experiments the thesis cites (Knight et al. 1995, Nowak et "
                         "al. 1997; tapdem.studies.tube), docs/reproduce/tube.md; or fig31: thesis Fig. 3.1, nu "
                         "after 650 taps at Gamma = 3, 4 and 5 at tapdem's protocol (p = 20, relaxation until bulk "
                         "rest; tapdem.studies.fig31), its row on docs/reproduce/chapter3.md")
    rp.add_argument("--bed", choices=("thesis", "small"),
                    help="thesis (default): 3456 spheres, 12 d x 12 d, 4 realizations x 60 taps (Chapter 3: "
                         "3 x 60, then 60 per branch; nu(Gamma) at 2, 4, 5 with 2 each); small: 144 spheres, "
                         "6 d x 6 d, 3 x 40, a quick check")
    rp.add_argument("--reduced", action="store_true", help="the same as --bed small")
    rp.add_argument("--out", metavar="DIR", help="directory of the pages (default: docs/reproduce, "
                                                 "docs/reproduce/small for --bed small)")
    rp.add_argument("--runs", default="reproduce-runs", metavar="DIR",
                    help="working directory of the ensembles (full run files with snapshots)")
    rp.add_argument("--kept", default="reproduce", metavar="DIR",
                    help="the compact thesis-bed ensembles the repository keeps (<DIR>/<chapter>)")
    rp.add_argument("--keep", action="store_true",
                    help="after running, compact each thesis-bed ensemble into --kept and write the pages from it")
    rp.add_argument("--no-history", action="store_true",
                    help="with --keep: leave the bulk-movement window out of the kept checkpoints (about half "
                         "the size; bulk_movement restarts its 10-tap window after a resume); Chapters 4 and 5, "
                         "the tube and fig31, whose pages read no bulk movement, are always kept so")
    rp.add_argument("--inputs", default="inputs", metavar="DIR", help="directory of the thesis scenes")
    rp.add_argument("--realizations", type=int, metavar="R", help="override the scale's realizations")
    rp.add_argument("--taps", type=int, metavar="N", help="override the scale's taps (Chapter 3: the branch point)")
    rp.add_argument("--then-taps", type=int, metavar="N", help="Chapter 3: override the taps of each branch")
    rp.add_argument("--sweep-taps", type=int, metavar="N",
                    help="Chapter 3 (thesis bed): the taps of the nu(Gamma) sweep, apart from the branch point "
                         "(Fig. 3.1: 650; the Gamma = 3 base goes on as Chapter 4's periodic case)")
    rp.add_argument("--to-state", action="store_true",
                    help="stop each realization once it has reached the thesis's state: 10 taps from tap 11 "
                         "on begun at nu = 0.636 +- 0.002 (the taps the matched-nu rows average); --taps is "
                         "then the bound (the campaign: --taps 300)")
    rp.add_argument("--cases", type=_names, metavar="NAME[,NAME...]",
                    help="run only these cases (and the cases their branches start from); the pages still "
                         "cover every case")
    rp.add_argument("--seeds", type=_ints, metavar="S[,S...]",
                    help="run only these seeds (of the realizations' seeds: 1..R with the thesis inputs)")
    rp.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler's workers")
    rp.add_argument("--workers", type=int, metavar="K", help="worker processes of the local cluster")
    rp.add_argument("--no-run", action="store_true",
                    help="only write the pages: from --kept (thesis bed) when it is there, else from --runs")
    rp.add_argument("--no-pages", action="store_true", help="only run the ensembles")
    rp.add_argument("--progress-every", type=float, default=30.0, metavar="SECONDS", help="seconds between progress lines")
    pl = sub.add_parser("plot", help="the thesis figure set of a run file or ensemble (PNG; PDF with --pdf)",
                        description="Write every figure that applies to the file (docs/analysis.md): "
                                    "<stem>_<kind>.png beside it or in --out.")
    pl.add_argument("file", help="run file (HDF5) or ensemble directory")
    pl.add_argument("--out", metavar="DIR", help="directory for the figures (default: beside the file)")
    pl.add_argument("--pdf", action="store_true", help="also write PDF")
    pl.add_argument("--after", type=int, metavar="N", help="ensembles: nu after N taps against Gamma "
                                                             "(default: the last tap every case reached)")
    ft = sub.add_parser("fit", help="fit the relaxation laws of thesis 1.2.2 to nu(tap)",
                        description="Fit the Knight, KWW, Linz, double-exponential and power laws to the "
                                    "solids fraction of a run (or of each case of an ensemble, weighted by "
                                    "its per-tap uncertainty); parameters with standard errors, AIC/BIC, the "
                                    "best law (docs/analysis.md).")
    ft.add_argument("file", help="run file (HDF5) or ensemble directory")
    ft.add_argument("--laws", help="comma-separated subset of: knight,kww,linz,double_exponential,power")
    ft.add_argument("--start-tap", type=int, default=0, metavar="N",
                    help="fit only from tap N on, counting taps from there (run files)")
    ft.add_argument("--criterion", choices=("aic", "aicc", "bic"), default="aic", help="chooses the best law")
    ft.add_argument("--weights", choices=("sem", "ci95"), default="sem",
                    help="ensembles: sigma = std/sqrt(count) (sem) or ci95/1.96")
    ft.add_argument("--json", action="store_true", help="print one JSON object")
    ex = sub.add_parser("export", help="write the snapshots for OVITO (extended XYZ) and ParaView (VTU + PVD)",
                        description="One frame per snapshot with radius, local nu and velocity per sphere: "
                                    "<stem>.xyz (OVITO) and <stem>.pvd + <stem>_vtu/ (ParaView).")
    ex.add_argument("file", help="run file (HDF5)")
    ex.add_argument("--out", metavar="DIR", help="directory (default: beside the file)")
    ex.add_argument("--format", choices=("xyz", "vtu", "all"), default="all", help="which files to write")
    ex.add_argument("--taps", type=int, nargs="+", metavar="T", help="only these snapshot taps")
    ex.add_argument("--no-wrap", action="store_true", help="write unwrapped positions (no periodic wrapping)")
    pt = sub.add_parser("plateaus", help="metastable plateaus and densification jumps in nu(tap)")
    pt.add_argument("file", help="run file (HDF5)")
    pt.add_argument("--json", action="store_true", help="print one JSON object")
    od = sub.add_parser("order", help="ordered (FCC/HCP) fraction per snapshot from Steinhardt bond order")
    od.add_argument("file", help="run file (HDF5)")
    od.add_argument("--taps", type=int, nargs="+", metavar="T", help="only these snapshot taps")
    od.add_argument("--json", action="store_true", help="print one JSON object")
    st = sub.add_parser("study", help="measured speed-accuracy studies (docs/accuracy.md)")
    st.add_argument("which", choices=("accuracy",), help="the study to run")
    st.add_argument("--out", default="docs/accuracy.md", help="page to write (default docs/accuracy.md)")
    st.add_argument("--quick", action="store_true", help="fewer values and steps (minutes, not tens of minutes)")
    st.add_argument("--thesis-bed", action="store_true",
                    help="the knobs against the thesis protocol on the thesis bed, as ensembles: writes only the "
                         "section 'Validation on the thesis bed' (docs/accuracy.md)")
    tb = st.add_argument_group("--thesis-bed options")
    tb.add_argument("--knobs", nargs="+", metavar="KNOB",
                    help="knobs to price (default all: bulk_rest rest p20 p30 sleep)")
    tb.add_argument("--solid", nargs="+", metavar="KNOB", help="of those knobs, the ones priced with solid walls "
                    "too, against a solid-wall reference (as a knob that is on by default always is)")
    tb.add_argument("--realizations", type=int, metavar="R", help="realizations per case (default 8)")
    tb.add_argument("--taps", type=int, metavar="N", help="taps per realization (default 30)")
    tb.add_argument("--runs", metavar="DIR", help="working directory of the runs (default reproduce-runs; the "
                                                  "ensemble goes to DIR/accuracy)")
    tb.add_argument("--kept", metavar="DIR", help="compact copy kept in the repository (default reproduce/accuracy)")
    tb.add_argument("--chapter4", metavar="DIR", help="kept Chapter 4 ensemble whose periodic runs seed the "
                                                      "reference (default reproduce/chapter4)")
    tb.add_argument("--keep", action="store_true", help="compact the ensemble into --kept after the runs")
    tb.add_argument("--no-history", action="store_true", help="with --keep: leave the bulk-movement window out")
    tb.add_argument("--no-run", action="store_true", help="only rewrite the section from what exists (--kept, "
                                                         "else --runs)")
    tb.add_argument("--input", metavar="SCENE.in", help="base scene (default inputs/ch4_periodic.in, the thesis bed)")
    tb.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler's workers")
    tb.add_argument("--workers", type=int, metavar="K", help="worker processes of the local cluster (default: cores)")
    tb.add_argument("--progress-every", type=float, default=30.0, metavar="SECONDS",
                    help="seconds between progress lines")
    pb = sub.add_parser("probe", help="the measurements behind the thesis-bed verdicts (docs/reproduce/README.md)",
                        description="Rerun a measurement that a section of docs/reproduce/README.md records, on the "
                                    "kept ensembles and runs; each only reads what it is given.")
    pbs = pb.add_subparsers(dest="probe", required=True)
    mn = pbs.add_parser("msd-vs-nu", help="two cases' MSD per tap fitted against nu: their ratio at equal nu",
                        description="Per realization, a straight line through the MSD per tap (x 1e7/d) against "
                                    "nu before the tap; the slope per 0.01 of nu and the MSD at --nu (mean and "
                                    "95 % CI over the realizations), then A over B at --nu beside A over B over "
                                    "the last 10 taps both cases reached. Exit 1 when a ratio is not finite.")
    mn.add_argument("ensemble", help="ensemble directory (say reproduce/chapter4)")
    mn.add_argument("case_a", metavar="CASE_A", help="say periodic_vertical_G3")
    mn.add_argument("case_b", metavar="CASE_B", help="say solid_vertical_G3")
    mn.add_argument("--nu", type=float, default=0.636,
                    help="the solids fraction to compare them at (default 0.636, random close packing, §6.3)")
    mn.add_argument("--axis", choices=("x", "y", "z"), default="y", help="the MSD component (default y)")
    mn.add_argument("--first", type=int, default=2, metavar="TAP",
                    help="the first tap of each realization the fits use (default 2: the tap from the poured bed "
                         "left out, as the recorded tables; the pages' rows fit from 11; 1 takes it in)")
    sm = pbs.add_parser("scene-msd", help="a kept run tapped further with one scene parameter changed",
                        description="From the checkpoint of RUNFILE, for each VALUE in turn, --taps taps on the "
                                    "thesis protocol (fixed tpour) with the scene field FIELD set to VALUE, each "
                                    "value from the same restored state: per tap MSD_x, MSD_y, MSD_z x 1e7/d and "
                                    "nu. One thread; the run file is only read. Give the file's own value too.")
    sm.add_argument("run", metavar="RUNFILE", help="run file with a checkpoint (say "
                                                   "reproduce/chapter4/runs/solid_vertical_G3/seed1.h5)")
    sm.add_argument("field", metavar="FIELD", help="a real scene parameter, by its Python name (say wall_friction, "
                                                   "friction, tangential_stiffness_ratio)")
    sm.add_argument("values", type=_floats, metavar="VALUE[,VALUE...]", help="the values to tap at, in turn")
    sm.add_argument("--taps", type=int, default=6, help="taps per value (default 6)")
    sm.add_argument("--set", type=_field_value, action="append", metavar="FIELD=VALUE",
                    help="another real scene field held at VALUE for every value (repeatable; say "
                         "wall_friction=0 while FIELD is floor_friction)")
    am = pbs.add_parser("alternating-msd", help="Chapter 5's alternating taps against the mean of the two directions",
                        description="The alternating taps' MSD per tap, the mean of the vertical and horizontal "
                                    "taps' and the horizontal weight w it implies (alternating = w horizontal + "
                                    "(1 - w) vertical), per component, paired by pour, over the last --taps taps; "
                                    "then the same from Table 5.1.")
    am.add_argument("ensemble", nargs="?", default="reproduce/chapter5",
                    help="ensemble with solid_vertical_G3, solid_horizontal_G3 and solid_alternating_G3 sharing "
                         "their pours (default reproduce/chapter5)")
    am.add_argument("--taps", type=int, default=10, help="the last taps to average, even (default 10, Table 5.1's)")
    po = pbs.add_parser("pour", help="the column pour against the pour by growing radii: nu0 and the wall layer",
                        description="For each scene file, seed and pour method, pour and settle, then one JSON "
                                    "line: nu0 (the pages' D9), the centre-based solids fraction of the layer "
                                    "within one diameter of the lateral planes and of the core inside it.")
    po.add_argument("inputs", nargs="+", metavar="SCENE", help="namelist files (say inputs/ch4_periodic.in)")
    po.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="pour seeds (default 1 2 3)")
    po.add_argument("--methods", nargs="+", default=["column", "grow"], choices=["column", "grow"],
                    help="pour methods (default both)")
    po.add_argument("--rate", type=float, default=50.0, help="draddt of the grow pour [%%/s] (default 50)")
    po.add_argument("--grow0", type=float, default=0.5, help="starting radii of the grow pour (default 0.5)")
    rs = pbs.add_parser("rest", help="how many taps end with the bed at rest, by the case's own rest criterion",
                        description="For each case of each ensemble and each tap direction: the taps whose end "
                                    "state meets the rest criterion of the case's relaxation policy (rest_ke and "
                                    "rest_speed, once), per realization and mean with its 95 % CI, and the median "
                                    "and largest rest_ke and max_speed.")
    rs.add_argument("ensembles", nargs="+", metavar="ENSEMBLE", help="ensemble directories (say reproduce/chapter4)")
    b = sub.add_parser("bench", help="particle-steps per second on the settled 3456-sphere thesis bed")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median reported)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--write", metavar="FILE", help="append a dated record to FILE (docs/performance.md)")
    b.add_argument("--no-cycle", action="store_true", help="skip the full tap-cycle measurements")
    b.add_argument("--input", metavar="SCENE.in",
                   help="the shipped scene whose default protocol taps_per_hour_default times "
                        "(default inputs/ch4_periodic.in)")
    b.add_argument("--bed", metavar="SCENE.in", help=argparse.SUPPRESS)  # tests: a small bench bed
    b.add_argument("--scaling", action="store_true",
                   help="cost per particle-step and memory per sphere from 1e3 to 1e6 spheres (FCC beds)")
    b.add_argument("--compare-lammps", action="store_true",
                   help="also run the same bed in LAMMPS (lmp on PATH) and print the ratios")
    b.add_argument("--rest-fractions", action="store_true",
                   help="one tap cycle of a settled bed: the fraction of spheres at rest every 0.01 s and the "
                        "share of particle-steps spent on them")
    b.add_argument("--from-run", metavar="RUN.h5",
                   help="with --rest-fractions: start from this run file's last checkpoint (default: the bench bed)")
    b.add_argument("--threads", type=_threads_arg, nargs="+", default=[1], metavar="T",
                   help="OpenMP threads of the core (default 1); several counts: the rates at each, "
                        "interleaved in one run, and their ratios to the first")
    b.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="overrides",
                   help="a scene parameter of the bench bed, by its Python name (e.g. sleep_speed=0.01, "
                        "steps_per_collision=30); repeatable. The tap cycle of --input keeps the file's own values")
    b.add_argument("--sort", action="store_true",
                   help="with --scaling: each size also with the spheres sorted in space at the table "
                        "rebuilds, interleaved with the unsorted runs, and the ratio")
    return p


def _relax(args, parser):
    """The RelaxPolicy of --relax and --rest-region. Either left out takes RelaxPolicy()'s default;
    --relax fixed without --rest-region is the thesis's relaxation, THESIS_RELAX (its at-rest flag
    over every sphere). --thesis-protocol sets it, so neither is allowed with it."""
    from .simulation import THESIS_RELAX, RelaxPolicy

    if args.thesis_protocol:
        given = [o for o, v in (("--relax", args.relax), ("--rest-region", args.rest_region)) if v is not None]
        if given:
            parser.error(f"--thesis-protocol sets the relaxation (a fixed tpour); not allowed with it: "
                         f"{', '.join(given)}")

    mode = RelaxPolicy().mode if args.relax is None else args.relax
    if args.rest_region is None:
        return RelaxPolicy(mode="rest") if mode == "rest" else THESIS_RELAX
    return RelaxPolicy(mode=mode, rest_region=args.rest_region)


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            return _run(args, parser)
        if args.command == "ensemble":
            return _ensemble(args, parser)
        if args.command == "reproduce":
            from .studies import reproduce

            words = args.chapter
            if words[0] == "keep":
                args.chapter, args.keep_chapters = "keep", tuple(words[1:])
            elif len(words) > 1 or "keep" in words:
                parser.error(f"reproduce: give one of chapter3, chapter4, chapter5, all, census, tube, fig31, or keep CHAPTER "
                             f"[CHAPTER ...]; got {' '.join(words)}")
            else:
                args.chapter = words[0]
            return reproduce.main(args)
        if args.command == "plot":
            return _plot(args)
        if args.command == "fit":
            return _fit(args)
        if args.command == "export":
            from .export import FORMATS, export_run

            formats = FORMATS if args.format == "all" else (args.format,)
            for name in export_run(args.file, args.out, formats, args.taps, wrap=not args.no_wrap):
                print(name)
            return 0
        if args.command == "plateaus":
            from .rundata import find_run_plateaus

            res = find_run_plateaus(args.file)
            print(_json(res.to_dict()) if args.json else res.summary())
            return 0
        if args.command == "order":
            return _order(args)
        if args.command == "study":
            if args.thesis_bed:
                if args.quick:
                    raise InputError("--quick: not with --thesis-bed (give --realizations and --taps)")
                from .studies import study_thesis

                return study_thesis.main(args)
            given = [o for o, v in (("--knobs", args.knobs), ("--solid", args.solid),
                                    ("--realizations", args.realizations), ("--taps", args.taps),
                                    ("--runs", args.runs), ("--kept", args.kept),
                                    ("--chapter4", args.chapter4), ("--keep", args.keep),
                                    ("--no-history", args.no_history), ("--no-run", args.no_run),
                                    ("--input", args.input), ("--scheduler", args.scheduler),
                                    ("--workers", args.workers)) if v not in (None, False)]
            if given:
                raise InputError(f"{given[0]}: only with --thesis-bed")
            from .studies.study import write_accuracy_page

            write_accuracy_page(args.out, quick=args.quick, log=lambda m: print(m, file=sys.stderr))
            return 0
        if args.command == "probe":
            from .studies import probe

            return probe.main(args)
        if args.command == "bench":
            from .studies import bench

            if args.repeats < 1:
                raise SystemExit("tapdem bench: --repeats must be >= 1")
            return bench.main(args)
    except TapdemError as exc:
        from .ensemble import EnsembleInterrupted
        from .errors import NumericalError
        from .experiment import RunInterrupted

        if isinstance(exc, RunInterrupted):
            print(f"tapdem: {exc}", file=sys.stderr)
            return 128 + exc.signum
        if isinstance(exc, EnsembleInterrupted):
            print(f"tapdem: {exc}", file=sys.stderr)
            return 128 + getattr(exc, "signum", 2)
        print(f"tapdem: error: {exc}", file=sys.stderr)
        return 3 if isinstance(exc, NumericalError) else 2
    return 0


def _json(obj) -> str:
    import json
    import math

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if hasattr(x, "tolist"):
            return clean(x.tolist())
        return x

    return json.dumps(clean(obj), indent=1)


def _plot(args) -> int:
    import os

    from .figures import write_ensemble_figures, write_figures

    formats = ("png", "pdf") if args.pdf else ("png",)
    skipped: list[str] = []
    if os.path.isdir(args.file):
        written = write_ensemble_figures(args.file, args.out, formats, skipped, n_taps=args.after)
    else:
        written = write_figures(args.file, args.out, formats, skipped)
    for name in written:
        print(name)
    for note in skipped:
        print(f"tapdem plot: skipped {note}", file=sys.stderr)
    return 0


def _fit(args) -> int:
    import os

    import tapdem

    from .analysis.fits import fit_ensemble_case
    from .rundata import fit_run
    from .errors import InputError

    laws = args.laws.split(",") if args.laws else None
    if os.path.isdir(args.file):
        if not hasattr(tapdem, "open_ensemble"):
            raise InputError(f"{args.file}: is a directory, but this tapdem cannot read ensembles yet "
                             "(tapdem.open_ensemble is missing); give a run file")
        ens = tapdem.open_ensemble(args.file)
        results = [fit_ensemble_case(ens[name], laws=laws, weights=args.weights, criterion=args.criterion,
                                     name=name) for name in ens.cases]
    else:
        results = [fit_run(args.file, laws=laws, start_tap=args.start_tap, criterion=args.criterion)]
    if args.json:
        print(_json(results[0].to_dict() if len(results) == 1 else [r.to_dict() for r in results]))
    else:
        print("\n\n".join(r.summary() for r in results))
    return 0


def _order(args) -> int:
    from .rundata import order_per_tap

    s = order_per_tap(args.file, taps=args.taps)
    if args.json:
        print(_json(s.as_dict()))
        return 0
    print(f"fractions of the spheres in the lowest 80 % of the fill height; floor and wall layers "
          f"{s.near:.4g} m wide")
    print(f"{'tap':>6} {'ordered':>8} {'fcc':>6} {'hcp':>6} {'bcc':>6} {'cluster':>8} {'floor':>6} "
          f"{'walls':>6} {'inside':>6} {'height/m':>9}")
    for k in range(s.taps.size):
        print(f"{s.taps[k]:>6d} {s.ordered[k]:>8.3f} {s.fcc[k]:>6.3f} {s.hcp[k]:>6.3f} {s.bcc[k]:>6.3f} "
              f"{s.largest_cluster[k]:>8.3f} {s.floor_ordered[k]:>6.3f} {s.wall_ordered[k]:>6.3f} "
              f"{s.interior_ordered[k]:>6.3f} {s.ordered_height[k]:>9.4f}")
    return 0


def _run(args, parser) -> int:
    from tqdm import tqdm

    from .experiment import Run, RunOptions, thesis_protocol
    from .scene import Scene

    if args.taps < 0:
        parser.error("--taps must be >= 0")
    bar = None
    show = not args.no_progress
    # redraw at most every 0.5 s on a terminal, every 30 s into a log file
    interval = 0.5 if sys.stderr.isatty() else 30.0
    last_draw = [0.0]

    def draw(force=False):
        now = time.monotonic()
        if force or now - last_draw[0] >= interval:
            bar.refresh()
            last_draw[0] = now

    def pour_progress(kind, cp):
        nonlocal bar
        if not show:
            return
        if bar is None:
            bar = tqdm(total=cp["relax_max"], desc="pour (steps)", unit="step", unit_scale=True, leave=False,
                       mininterval=interval)
        bar.n = cp["steps"]
        draw()

    if args.resume:
        given = [f"--{k.replace('_', '-')}" for k in ("scene", "output", "gamma", "direction", "walls", "seed",
                                                       "overwrite", "thesis_protocol")
                 if getattr(args, k) not in (None, False)]
        if args.sort:
            given.append("--sort")
        if given:
            parser.error(f"--resume continues a run as it was started; not allowed with it: {', '.join(given)}")
        run = Run.resume(args.resume, threads=args.threads)
    else:
        if not args.scene or not args.output:
            parser.error("a new run needs SCENE.in and -o RUN.h5 (or --resume RUN.h5)")
        scene = Scene.from_namelist(args.scene)
        changes = {}
        if args.gamma is not None:
            changes["gamma"] = args.gamma
        if args.direction is not None:
            changes["tap_direction"] = args.direction
        if args.walls is not None:
            changes["lateral_walls"] = args.walls
        if args.seed is not None:
            changes["seed"] = args.seed
        if args.msd:
            changes["msd"] = True
        if changes:
            scene = scene.replace(**changes)
        options = RunOptions(relax=_relax(args, parser),
                             snapshot_every=args.snapshot_every,
                             checkpoint_every=args.checkpoint_every, voronoi=not args.no_voronoi,
                             threads=1 if args.threads is None else args.threads, sort=args.sort)
        if args.thesis_protocol:
            scene, options = thesis_protocol(scene, options)
        run = Run.create(scene, args.output, options=options, overwrite=args.overwrite,
                         command=" ".join(["tapdem"] + sys.argv[1:]), progress=pour_progress)
        if bar is not None:
            bar.close()
            bar = None
        pr = run.sim.pour_record
        print(f"poured: nu = {pr.solids_fraction:.4f}, fill height {pr.fill_height:.4f} m, "
              f"{pr.time:.3f} s settled ({'at rest' if pr.at_rest else 'time bound reached'}), "
              f"{pr.wall_seconds:.1f} s wall", file=sys.stderr)
    start = run.n_taps
    if show:
        bar = tqdm(total=args.taps, desc="taps", unit="tap", dynamic_ncols=True, mininterval=interval,
                   bar_format="{l_bar}{bar}| {n:.2f}/{total} [{elapsed}<{remaining}{postfix}]")
    done = [0]

    def progress(rec, fraction):
        if bar is None:
            return
        if rec is None:
            bar.n = done[0] + fraction
            draw()
        else:
            done[0] += 1
            bar.n = done[0]
            bar.set_postfix_str(f"tap {rec.tap}, nu {rec.solids_fraction:.4f}, {rec.wall_seconds:.1f} s/tap",
                                refresh=False)
            draw(force=done[0] == args.taps or sys.stderr.isatty())

    try:
        with run:
            records = run.run(args.taps, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if records:
        last = records[-1]
        print(f"{run.writer.path}: taps {start + 1}-{last.tap} done, nu = {last.solids_fraction:.4f}",
              file=sys.stderr)
    if run.stopped:
        print(f"{run.writer.path}: {run.stopped}", file=sys.stderr)
    return 0


def _ensemble(args, parser) -> int:
    import os
    import signal

    from . import ensemble as E
    from .experiment import RunOptions, thesis_protocol
    from .scene import Scene

    modes = [m for m in ("scene", "resume", "stats_only") if getattr(args, m)]
    if len(modes) != 1:
        parser.error("ensemble: give SCENE.in (a new or extended ensemble), --resume DIR or --stats-only DIR")
    if args.stats_only:
        path = E.write_statistics(args.stats_only)
        print(path)
        return 0
    command = " ".join(["tapdem"] + sys.argv[1:])
    if args.resume:
        given = [f"--{k.replace('_', '-')}" for k in ("out", "realizations", "taps", "gamma", "walls", "direction",
                                                       "then_taps", "ramp", "taps_per_step", "seed", "msd",
                                                       "thesis_protocol")
                 if getattr(args, k) not in (None, False)]
        if args.then_gamma:
            given.append("--then-gamma")
        if given:
            parser.error(f"--resume runs the ensemble as recorded; not allowed with it: {', '.join(given)}")
        specs, out = E.manifest_specs(args.resume), args.resume
    else:
        if not args.out:
            parser.error("ensemble: a new ensemble needs --out DIR")
        if args.realizations is None:
            parser.error("ensemble: --realizations R is required")
        scene = Scene.from_namelist(args.scene)
        if args.msd:
            scene = scene.replace(msd=True)
        options = RunOptions(relax=_relax(args, parser),
                             snapshot_every=args.snapshot_every, voronoi=not args.no_voronoi)
        if args.thesis_protocol:
            scene, options = thesis_protocol(scene, options)
        spec = E.ensemble_spec(scene, realizations=args.realizations, taps=args.taps, gammas=args.gamma,
                               walls=args.walls, directions=args.direction, seed=args.seed,
                               then_gammas=args.then_gamma, then_taps=args.then_taps,
                               ramp=tuple(args.ramp) if args.ramp else None, taps_per_step=args.taps_per_step,
                               ramp_down=not args.ramp_up_only, options=options)
        specs, out = [spec], args.out
    every = args.progress_every if args.progress_every is not None else (1.0 if sys.stderr.isatty() else 30.0)
    if every <= 0:
        parser.error("--progress-every must be > 0")
    tty = sys.stderr.isatty()

    def show(p):
        end = "" if tty and p.done + p.failed < p.realizations else "\n"
        print(("\r" if tty else "") + f"ensemble {out}: {p.line()}", end=end, file=sys.stderr, flush=True)

    for spec in specs:
        print(f"ensemble {os.path.abspath(out)}: {', '.join(c.name for c in spec.cases)}: {len(spec.seeds)} "
              f"realizations, seeds {spec.seeds[0]}..{spec.seeds[-1]}", file=sys.stderr)

    stopped_by = [signal.SIGINT]

    def on_term(signum, frame):
        stopped_by[0] = signum
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        report = E.run_ensemble(specs, out, scheduler=args.scheduler, workers=args.workers,
                                progress=None if args.no_progress else show, progress_every=every, command=command)
    except E.EnsembleInterrupted as exc:
        exc.signum = int(stopped_by[0])
        raise
    finally:
        signal.signal(signal.SIGTERM, old)
    for case, seed, message in report.failures:
        print(f"tapdem: error: case {case} seed {seed}: {message}", file=sys.stderr)
    omp = {r["omp_num_threads"] for r in report.results} - {"1"}
    if omp:
        print(f"tapdem: warning: some workers ran with OMP_NUM_THREADS={', '.join(map(str, omp))}; "
              "start workers with OMP_NUM_THREADS=1 and --nthreads 1", file=sys.stderr)
    print(f"statistics: {report.statistics}", file=sys.stderr)
    return 0 if not report.failures else 4


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

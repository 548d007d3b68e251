"""Command line: ``walkbmi <stage> [--json] [--out DIR]``.

Stages read the previous stage's artifacts from the output folder and write their own there, so
a run can resume. With ``--json`` the last line of stdout is one JSON object with the stage's
figures. Errors print one line naming the problem and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from walkbmi.jsonable import jsonable

#: the stages of the full design, in order
DESIGN_STAGES = ("model", "gait", "orbit", "poincare", "bmi", "simulate", "replay")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON summary")
    p.add_argument("--data", type=Path, default=None,
                   help="model data file (default: the packaged 1.75 m / 75 kg human)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="walkbmi", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="stage", required=True)
    m = sub.add_parser("model", help="build/check the biped model, export URDF")
    _common(m)
    m.add_argument("--regenerate", action="store_true",
                   help="re-derive the dynamics and rewrite the generated code")
    m.add_argument("--urdf", type=Path, default=None, help="where to write the URDF")
    m.add_argument("--states", type=int, default=20,
                   help="random states for the Pinocchio cross-check (default 20)")
    m.add_argument("--seed", type=int, default=None, help="seed of the cross-check states")
    g = sub.add_parser("gait", help="optimize a periodic gait (collocation + IPOPT), verify it")
    _common(g)
    g.add_argument("--speed", type=float, default=0.8, help="average speed, m/s (default 0.8)")
    o = sub.add_parser("orbit", help="invariant closed-loop orbit from the gait (Newton)")
    _common(o)
    pc = sub.add_parser("poincare", help="Poincare Jacobian A(xi) by variational equations")
    _common(pc)
    pc.add_argument("--xi", type=Path, default=None,
                    help="xi file (.npz from `walkbmi bmi`, or .npy; default: xi0)")
    pc.add_argument("--no-fd", action="store_true", help="skip the finite-difference check")
    b = sub.add_parser("bmi", help="iterative BMI: from xi0 to rho(A(xi)) <= --rho-target")
    _common(b)
    b.add_argument("--rho-target", type=float, default=0.75)
    b.add_argument("--max-iterations", type=int, default=8)
    b.add_argument("--weight", type=float, default=1000.0, help="w of the cost (19), > 0")
    b.add_argument("--gain-penalty", type=float, default=None,
                   help="mu of the feedback-gain penalty (default 1e-4; 0 = the paper's cost)")
    s = sub.add_parser("simulate", help="closed-loop walk from a perturbed start, xi* vs xi0")
    _common(s)
    s.add_argument("--xi", type=Path, default=None,
                   help="xi file (default: OUT/xi_star.npz, else the packaged design)")
    s.add_argument("--steps", type=int, default=100, help="steps to walk (default 100)")
    for name, unit in (("yaw", "deg"), ("roll", "deg"), ("pitch", "deg"),
                       ("torso-rate", "rad/s"), ("joint-rate", "rad/s")):
        s.add_argument(f"--{name}", type=float, default=None,
                       help=f"perturbation of the start: {name} ({unit}; default: "
                            "walkbmi.validation.Perturbation)")
    s.add_argument("--no-xi0", action="store_true", help="skip the comparison run with xi0")
    r = sub.add_parser("replay", help="Meshcat replay of the simulated walk -> figures/walk.html")
    _common(r)
    r.add_argument("--fps", type=float, default=30.0)
    d = sub.add_parser("design", help="run every stage in order (resumes from --out)")
    _common(d)
    return parser


def _print_summary(stage: str, summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(jsonable(summary)))
        return
    print(f"walkbmi {stage}:")
    for k, v in summary.items():
        if isinstance(v, dict):
            print(f"  {k}:")
            for kk, vv in v.items():
                print(f"    {kk}: {vv:.3g}" if isinstance(vv, float) else f"    {kk}: {vv}")
        else:
            print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")


#: the artifact whose presence (with the stage's JSON summary) marks a stage as finished
ARTIFACTS = {"gait": "gait.npz", "orbit": "orbit.npz", "poincare": "A.npy",
             "bmi": "xi_star.npz", "simulate": "closed_loop.npz", "replay": "figures/walk.html"}


def _resumable(stage: str, out: Path, data) -> dict | None:
    """The saved summary of a finished stage whose artifact is valid for this model, or None."""
    from walkbmi.model.numeric import BipedModel

    artifact = ARTIFACTS.get(stage)
    summary = out / f"{stage}.json"
    if artifact is None or not (out / artifact).exists() or not summary.exists():
        return None
    try:
        model = BipedModel(data)
        if stage == "gait":
            from walkbmi.gait.gaitfile import load_gait

            load_gait(out / artifact, model)
        elif stage in ("orbit", "bmi"):
            from walkbmi.poincare.orbit import load_orbit
            from walkbmi.control.xifile import load_xi
            from walkbmi.hybrid import HybridModel

            orbit = load_orbit(out / "orbit.npz", HybridModel(model))
            if stage == "bmi":
                load_xi(out / artifact, orbit)
    except Exception:  # noqa: BLE001 - anything unusable is simply recomputed
        return None
    return json.loads(summary.read_text())


def design(args) -> dict:
    """Every stage in order; finished stages found in ``--out`` are reused (resume)."""
    from tqdm import tqdm

    from walkbmi import stages

    t0 = time.perf_counter()
    summary, seconds, resumed = {}, {}, []
    stale = False  # once a stage is recomputed, every later stage is recomputed too
    bar = tqdm(DESIGN_STAGES, desc="walkbmi design", file=sys.stderr)
    for stage in bar:
        bar.set_postfix(stage=stage)
        t = time.perf_counter()
        previous = None if stale else _resumable(stage, args.out, args.data)
        stale = stale or (previous is None and stage != "model")  # the model is only checked
        if previous is not None:
            summary[stage] = previous
            resumed.append(stage)
        elif stage == "model":
            summary[stage] = stages.model_stage(args.out, data=args.data)
        elif stage == "gait":
            summary[stage] = stages.gait_stage(args.out, data=args.data)
        elif stage == "orbit":
            summary[stage] = stages.orbit_stage(args.out, data=args.data,
                                                log=lambda m: bar.write(m))
        elif stage == "poincare":
            summary[stage] = stages.poincare_stage(args.out, data=args.data)
        elif stage == "bmi":
            summary[stage] = stages.bmi_stage(args.out, data=args.data,
                                              log=lambda m: bar.write(m))
        elif stage == "simulate":
            summary[stage] = stages.simulate_stage(args.out, data=args.data)
        elif stage == "replay":
            summary[stage] = stages.replay_stage(args.out, data=args.data)
        seconds[stage] = time.perf_counter() - t
    total = time.perf_counter() - t0
    sim = summary["simulate"]
    summary.update(stages=list(DESIGN_STAGES), resumed=resumed, stage_seconds=seconds,
                   stage_share={k: v / total for k, v in seconds.items()},
                   fell_with_xi0=sim.get("fell_with_xi0"),
                   final_distance_xi_star=sim["final_distance_xi_star"], steps=sim["steps"],
                   rho_xi0=summary["bmi"]["rho"][0], rho_xi_star=summary["bmi"]["rho"][-1],
                   replay_file=summary["replay"]["replay_file"], total_seconds=total)
    bar.write(_design_report(summary))
    return summary


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.2e}"


def _design_report(s: dict) -> str:
    """The human-readable final summary of ``walkbmi design``."""
    b, sim = s["bmi"], s["simulate"]
    lines = [
        "walkbmi design: done in {:.0f} s ({})".format(
            s["total_seconds"], ", ".join(f"{k} {v:.0f} s" for k, v in
                                          s["stage_seconds"].items())),
        f"  spectral radius rho(A): {b['rho'][0]:.4f} (xi0) -> {b['rho'][-1]:.4f} (xi*) in "
        f"{b['iterations']} BMI iterations",
        f"  {sim['steps']} steps with xi*: {sim['status_xi_star']} ({sim['reason_xi_star'] or 'ok'})"
        f", distance to the orbit {_fmt(sim['final_distance_xi_star'])}; with xi0: "
        f"{sim.get('status_xi0')} ({sim.get('reason_xi0') or 'ok'}), distance "
        f"{_fmt(sim.get('final_distance_xi0'))}",
        f"  figures and replay in {Path(s['replay_file']).parent}",
    ]
    return "\n".join(lines)


def run(args) -> dict:
    from walkbmi import stages

    if args.stage == "model":
        return stages.model_stage(args.out, data=args.data, regenerate=args.regenerate,
                                  urdf=args.urdf, n_states=args.states, seed=args.seed)
    if args.stage == "gait":
        return stages.gait_stage(args.out, speed=args.speed, data=args.data)
    if args.stage == "orbit":
        return stages.orbit_stage(args.out, data=args.data,
                                  log=lambda m: print(m, file=sys.stderr))
    if args.stage == "poincare":
        return stages.poincare_stage(args.out, data=args.data, xi_file=args.xi,
                                     finite_differences=not args.no_fd)
    if args.stage == "bmi":
        return stages.bmi_stage(args.out, data=args.data, rho_target=args.rho_target,
                                max_iterations=args.max_iterations, w=args.weight,
                                log=lambda m: print(m, file=sys.stderr),
                                **({} if args.gain_penalty is None else
                                   {"mu": args.gain_penalty}))
    if args.stage == "simulate":
        from walkbmi.validation import Perturbation

        given = {"yaw_deg": args.yaw, "roll_deg": args.roll, "pitch_deg": args.pitch,
                 "torso_rate": args.torso_rate, "joint_rate": args.joint_rate}
        perturbation = Perturbation(**{k: v for k, v in given.items() if v is not None})
        return stages.simulate_stage(args.out, data=args.data, xi_file=args.xi,
                                     n_steps=args.steps, perturbation=perturbation,
                                     compare_xi0=not args.no_xi0)
    if args.stage == "replay":
        return stages.replay_stage(args.out, data=args.data, fps=args.fps)
    if args.stage == "design":
        return design(args)
    raise AssertionError(args.stage)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from walkbmi.bmi.step import BMIError
    from walkbmi.poincare.orbit import OrbitError
    from walkbmi.control.params import XiError
    from walkbmi.gait.gaitfile import GaitFileError
    from walkbmi.gait.generate import GaitVerificationError
    from walkbmi.gait.nlp import GaitSolveError
    from walkbmi.gait.polish import PolishError
    from walkbmi.model.anthropometry import ModelDataError
    from walkbmi.model.numeric import StaleModelError

    try:
        summary = run(args)
    except (ModelDataError, StaleModelError, OSError, ValueError, GaitSolveError,
            GaitVerificationError, PolishError, GaitFileError, OrbitError, XiError, BMIError) as exc:
        print(f"walkbmi {args.stage}: error: {exc}", file=sys.stderr)
        return 2
    _print_summary(args.stage, summary, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

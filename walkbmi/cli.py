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

from walkbmi.jsonable import jsonable
from walkbmi.library import LIBRARY_STAGE
from walkbmi.stages import DESIGN_ORDER, STAGES

#: the stages of the full design, in order (the registry's, :data:`walkbmi.stages.STAGES`)
DESIGN_STAGES = DESIGN_ORDER

#: every subcommand's stage: the pipeline's, and the library that runs them per speed
COMMANDS = {**STAGES, LIBRARY_STAGE.name: LIBRARY_STAGE}


def _common(p: argparse.ArgumentParser, default_out: Path = Path("out"),
            uses_data: bool = True) -> None:
    p.add_argument("--out", type=Path, default=default_out,
                   help=f"output folder (default: {default_out})")
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON summary")
    if uses_data:
        p.add_argument("--data", type=Path, default=None,
                       help="model data file (default: the packaged 1.75 m / 75 kg human)")


def _files(stage) -> str | None:
    """The help epilog: the files a stage reads from and writes to its output folder."""
    lines = []
    if stage.inputs:
        lines.append("reads from --out: " + ", ".join(stage.inputs))
    if stage.outputs:
        lines.append("writes to --out: " + ", ".join(stage.outputs))
    return "\n".join(lines) or None


def build_parser() -> argparse.ArgumentParser:
    """One subcommand per registered stage (:data:`walkbmi.stages.STAGES`), plus ``design``."""
    parser = argparse.ArgumentParser(prog="walkbmi", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="stage", required=True)
    for stage in COMMANDS.values():
        p = sub.add_parser(stage.name, help=stage.help, epilog=_files(stage),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        _common(p, stage.default_out, stage.uses_data)
        for o in stage.options:
            extra = ({"action": o.action} if o.action else
                     {"type": o.type, "metavar": o.flag.lstrip("-").replace("-", "_").upper()})
            p.add_argument(o.flag, dest=o.dest, default=o.default_for(stage.run), help=o.help,
                           **extra)
    d = sub.add_parser("design", help="run every stage in order (resumes from --out): "
                                      + ", ".join(DESIGN_ORDER))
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


def design(args) -> dict:
    """Every stage in order; finished stages found in ``--out`` are reused (resume)."""
    from tqdm import tqdm

    from walkbmi.compiled import compile_stats

    t0 = time.perf_counter()
    summary, seconds, resumed, compiling = {}, {}, [], {}
    stale = False  # once a stage is recomputed, every later stage is recomputed too
    bar = tqdm(DESIGN_ORDER, desc="walkbmi design", file=sys.stderr)
    for name in bar:
        bar.set_postfix(stage=name)
        stage = STAGES[name]
        t, c = time.perf_counter(), compile_stats()["seconds"]
        previous = None if stale else stage.finished(args.out, args.data)
        # a stage without a finished-marker (the model) is only a check: it forces nothing
        stale = stale or (previous is None and stage.done is not None)
        if previous is not None:
            summary[name] = previous
            resumed.append(name)
        else:
            summary[name] = stage(args.out, data=args.data, log=lambda m: bar.write(m))
        seconds[name] = time.perf_counter() - t
        compiling[name] = compile_stats()["seconds"] - c
        if name == "gait":  # the NLP kept for a next gait is of no use to the later stages
            from walkbmi.gait.nlp import release_gait_nlp

            release_gait_nlp()
    total = time.perf_counter() - t0
    sim = summary["simulate"]
    summary.update(stages=list(DESIGN_ORDER), resumed=resumed, stage_seconds=seconds,
                   stage_share={k: v / total for k, v in seconds.items()},
                   fell_with_xi0=sim.get("fell_with_xi0"),
                   final_distance_xi_star=sim["final_distance_xi_star"], steps=sim["steps"],
                   rho_xi0=summary["bmi"]["rho"][0], rho_xi_star=summary["bmi"]["rho"][-1],
                   replay_file=summary["replay"]["replay_file"], total_seconds=total,
                   compile_seconds=sum(compiling.values()), stage_compile_seconds=compiling,
                   compiled_functions=compile_stats()["functions"])
    bar.write(_design_report(summary))
    return summary


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.2e}"


def _design_report(s: dict) -> str:
    """The human-readable final summary of ``walkbmi design``."""
    b, sim = s["bmi"], s["simulate"]
    lines = [
        "walkbmi design: done in {:.0f} s ({}); compiling C: {:.0f} s ({} functions, once "
        "per machine)".format(
            s["total_seconds"], ", ".join(f"{k} {v:.0f} s" for k, v in
                                          s["stage_seconds"].items()),
            s["compile_seconds"], s["compiled_functions"]),
        f"  spectral radius rho(A): {b['rho'][0]:.4f} (xi0) -> {b['rho'][-1]:.4f} (xi*) in "
        f"{b['iterations']} BMI iterations",
        f"  {sim['steps']} steps, {sim.get('contact', 'unilateral')} contacts, with xi*: "
        f"{sim['status_xi_star']} ({sim['reason_xi_star'] or 'ok'})"
        f", distance to the orbit {_fmt(sim['final_distance_xi_star'])}; with xi0: "
        f"{sim.get('status_xi0')} ({sim.get('reason_xi0') or 'ok'}), distance "
        f"{_fmt(sim.get('final_distance_xi0'))}",
        f"  figures and replay in {Path(s['replay_file']).parent}",
    ]
    return "\n".join(lines)


def run(args) -> dict:
    """Run the subcommand of ``args`` (from :func:`build_parser`); returns its summary."""
    if args.stage == "design":
        return design(args)
    stage = COMMANDS[args.stage]
    return stage(args.out, data=getattr(args, "data", None),
                 log=lambda m: print(m, file=sys.stderr), **stage.keywords(vars(args)))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from walkbmi.stages import pipeline_errors

    try:
        summary = run(args)
    except (OSError, ValueError, *pipeline_errors()) as exc:
        print(f"walkbmi {args.stage}: error: {exc}", file=sys.stderr)
        return 2
    _print_summary(args.stage, summary, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

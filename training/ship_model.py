"""Package a training checkpoint as the bundled default model, with its provenance.

    python -m training.ship_model RUN_DIR [RUN_DIR ...] --report REPORT.json [--out PATH]
        [--weights CKPT] [--init-from CKPT]

Takes the weights of the last RUN_DIR's ``checkpoints/last.pt`` (or of ``--weights``, e.g.
a mean of its checkpoints written by ``training.average_weights``) and writes them (fp32,
or fp16 with ``--fp16``; our checkpoint format, atomically) to
`semarflow_core/weights/semarflow_synth.pt`, whose sha256 it records in
`semarflow_core/bundled_model.py` (checked at every load), with metadata: the resolved
recipe of every run (a run continued from another with ``model.init`` is a phase of the
same training, and the phases recorded in the checkpoint the first run started from come
first), what each phase trained on (generator version, unsupervised / supervised), total
iterations, the synthetic data seeds, and the `synth-val` metrics of the accuracy report
(``benchmarks/accuracy_synth_val.py --out``).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import yaml

from semarflow_core.bundled_model import record_sha256, sha256_of
from semarflow_core.checkpoint import load_checkpoint, save_checkpoint
from semarflow_core.estimator import DEFAULT_CHECKPOINT

SUMMARY_KEYS = ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_fg", "Fl_bg", "seconds_per_pair")


def _phase(run_dir: Path, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """One run as a phase of the training; `meta`: the metadata of the checkpoint of it
    that ships (default its last.pt's), whose iteration and averaging are recorded."""
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    if meta is None:
        meta = load_checkpoint(run_dir / "checkpoints" / "last.pt").metadata
    seeds = [{"first_seed": int(s["dataset"].get("seed_offset", 0)),
              "pairs": int(s["dataset"].get("num_pairs", 0)),
              "type": s["dataset"].get("type"),
              "generator": int(s["dataset"].get("generator", 1))}
             for s in cfg["data"]["stages"]]
    phase = {"run": run_dir.name, "iterations": int(meta["iteration"]), "config": cfg,
             "train_data": seeds, "validation": meta.get("validation", {})}
    if "weights" in meta:  # a moving average (optim.ema_decay) or a mean of checkpoints
        phase["weights"] = meta["weights"]
    if "averaged_from" in meta:
        phase["averaged_from"] = meta["averaged_from"]
    changes = config_changes(run_dir / "train.log")
    if changes:  # config.yaml is the config at the end; these say what changed when
        phase["config_changes"] = changes
    return phase


def config_changes(train_log: Path) -> list[str]:
    """The run's resumes that changed its config (`# resumed at iteration N with --set
    ...` lines of train.log), in order."""
    if not train_log.is_file():
        return []
    return [line.split("resumed at ", 1)[1].strip()
            for line in train_log.read_text().splitlines()
            if line.startswith("#") and "resumed at iteration" in line and "--set" in line]


def _inherited_phases(run_dir: Path, init_from: Path | None = None,
                      shipped_runs: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """The phases recorded in the checkpoint the first run started from (`init_from`, by
    default its `model.init`), so a model fine-tuned from the bundled one keeps its whole
    history. A start checkpoint whose history ends with runs being shipped is an earlier
    shipping of those runs (the file at `model.init` was replaced since): the phases before
    them are the run's start. One that holds them with other runs after them is refused:
    the run's own start must then be given with --init-from."""
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    init = init_from or (cfg.get("model") or {}).get("init")
    if not init:
        return []
    path = Path(init)
    if not path.is_file():
        raise SystemExit(f"error: {run_dir} started from {init}, which is not here: its "
                         "training history cannot be recorded (give it with --init-from)")
    phases = list(load_checkpoint(path).metadata.get("phases", []))
    first_again = next((i for i, p in enumerate(phases) if p.get("run") in shipped_runs), None)
    if first_again is None:
        return phases
    if all(p.get("run") in shipped_runs for p in phases[first_again:]):
        return phases[:first_again]
    again = sorted({p.get("run") for p in phases} & set(shipped_runs))
    raise SystemExit(f"error: {path} records run(s) {', '.join(again)} followed by other runs: "
                     f"it is not the checkpoint {run_dir} started from; give that one with "
                     "--init-from")


def _is_supervised(phase: dict[str, Any]) -> bool:
    sup = (phase["config"].get("loss") or {}).get("supervised") or {}
    return float(sup.get("weight", 0.0) or 0.0) > 0.0


def _resumed_generators(phase: dict[str, Any]) -> set[int]:
    """Generators a phase switched to at a resume (`--set ...generator=N` in its
    config_changes): its final config names only the last one."""
    return {int(m) for change in phase.get("config_changes", [])
            for m in re.findall(r"dataset\.generator=(\d+)", change)}


def trained_on(phases: list[dict[str, Any]]) -> str:
    """One line: the data and the training signal of every phase."""
    gens = sorted({d.get("generator", 1) for p in phases for d in p["train_data"]}
                  | {g for p in phases for g in _resumed_generators(p)})
    sup = [p["run"] for p in phases if _is_supervised(p)]
    signal = ("unsupervised (the paper's passes)" if not sup else
              "unsupervised (the paper's passes) in every phase, plus a supervised "
              f"multi-scale EPE on the generator's exact flow in {', '.join(sup)}")
    names = [str(g) for g in gens]
    listed = names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"
    return (f"procedural street scenes (training.synth, generator{'s' if len(names) > 1 else ''} "
            f"{listed}), {signal}{_weights_text(phases[-1])}")


def _weights_text(phase: dict[str, Any]) -> str:
    """How the shipped weights were taken from the last phase, when not as trained."""
    avg = phase.get("weights") or {}
    if "ema_decay" in avg:
        return (f"; the shipped weights are the moving average (decay {avg['ema_decay']}, a "
                f"window of about {round(1 / (1 - avg['ema_decay']))} iterations) kept over "
                f"the last {avg['ema_updates']} iterations of {phase['run']}")
    if "mean_of_iterations" in avg:
        its = " and ".join(str(i) for i in avg["mean_of_iterations"])
        return f"; the shipped weights are the mean of {phase['run']}'s weights at iterations {its}"
    return ""


def stored_weights(state_dict: dict[str, Any], fp16: bool = False) -> dict[str, Any]:
    """The weights as the bundled file stores them: unchanged, or with `fp16` floating
    tensors in fp16 (half the file; loading casts them back to the model's fp32)."""
    if not fp16:
        return state_dict
    return {k: v.half() if v.is_floating_point() else v for k, v in state_dict.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories, in training order")
    parser.add_argument("--report", type=Path, required=True,
                        help="JSON written by benchmarks/accuracy_synth_val.py --out")
    parser.add_argument("--method", help="row of the report holding this model's numbers")
    parser.add_argument("--weights", type=Path,
                        help="checkpoint of the last run whose weights ship (default its "
                             "checkpoints/last.pt), e.g. a mean written by "
                             "training.average_weights")
    parser.add_argument("--init-from", type=Path, metavar="CKPT",
                        help="the checkpoint the first run started from, whose history comes "
                             "first (default: its model.init; needed once that file has been "
                             "replaced, e.g. `git show REV:semarflow_core/weights/"
                             "semarflow_synth.pt > start.pt`)")
    parser.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT)
    parser.add_argument("--fp16", action="store_true",
                        help="store the weights in fp16 (half the file). Measured for v9: "
                             "the OpenVINO fp32 path is unchanged, the bf16 path moves the "
                             "KITTI sample's Fl by 0.13 points, over the 0.1 the bundled "
                             "model may move, so the bundled file stays fp32 (docs/results.md)")
    parser.add_argument("--input-size", metavar="HxW",
                        help="network size FlowEstimator and the node use by default for this "
                             "model (default: the '@HxW' of --method, else the training size)")
    args = parser.parse_args()

    last = load_checkpoint(args.weights or args.runs[-1] / "checkpoints" / "last.pt")
    names = tuple(r.name for r in args.runs)
    phases = (_inherited_phases(args.runs[0], args.init_from, names)
              + [_phase(r) for r in args.runs[:-1]]
              + [_phase(args.runs[-1], last.metadata)])
    report = json.loads(args.report.read_text())
    rows = report["results"]
    method = args.method or next(k for k in rows if k.startswith("SemARFlow"))
    size_text = args.input_size or (re.search(r"@(\d+x\d+)", method) or [None, None])[1]
    input_size = ([int(v) for v in size_text.split("x")] if size_text
                  else list(phases[-1]["config"]["data"]["size"]))
    metadata = {
        "name": "semarflow_synth",
        "trained_on": trained_on(phases),
        "iterations": sum(p["iterations"] for p in phases),
        "image_size": phases[-1]["config"]["data"]["size"],
        "input_size": input_size,
        "phases": phases,
        "synth_val": {"method": method, "pairs": report["pairs"], "machine": report["machine"],
                      **{k: v for k, v in rows[method].items()
                         if k not in ("per_class", "per_pair")},
                      "per_class": rows[method].get("per_class", {})},
        # the same weights at other network sizes / precisions, and the classical methods
        "synth_val_other_rows": {name: {k: v for k, v in row.items() if k in SUMMARY_KEYS}
                                 for name, row in rows.items() if name != method},
    }
    save_checkpoint(args.out, last.config, stored_weights(last.state_dict, args.fp16), metadata)
    if args.out.resolve() == DEFAULT_CHECKPOINT.resolve():
        record_sha256(sha256_of(args.out))  # checked before every load of the default model
    print(f"wrote {args.out} ({args.out.stat().st_size / 2**20:.1f} MiB): "
          f"{metadata['iterations']} iterations, synth-val EPE "
          f"{rows[method]['EPE_all']:.2f} px, Fl {rows[method]['Fl_all']:.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

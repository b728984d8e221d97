"""Leave-one-family-out: how a collision recipe does on kinds of barn it never trained on.

Fold k holds out the k-th family of every axis at once (:data:`freespace.synth.barn_families.FAMILY_AXES`; an
axis with fewer families holds none out in the later folds), trains the recipe on a set drawn from the other
families (``barn generate --hold-out ...``), then measures it on one test set per axis whose frames all show
that axis's held-out family, the other axes drawn from the families it trained on: each family is held out and
measured exactly once over the folds. Also measures every fold's model on the classic scenes and, with
``--extra-data``, on other sets (a second generator's). Prints, per held-out family, the accuracy and the
false alarms on clear no-collision frames (no cow part within 5 cm of the face), then the worst family.

Everything goes through the command line a user has (``barn generate``, ``collision train``, ``collision eval
--json``), so the figures are the commands' own. Runs resume: a fold whose checkpoint exists is not trained again,
a set whose card exists is not generated again. Usage (sizes of the README's figure)::

    python benchmarks/collision_families.py --out families --per-class 1000 --test-per-class 100 --workers 2 \\
        --threads 2 -- --epochs 16

``--families AXIS=F1,F2 ...`` restricts the families the folds draw from and hold out (as ``barn generate
--families`` does; e.g. the five fence designs the simulator drew before ``mesh`` and ``gate`` existed:
``--families fence=post_and_rail,neck_rail,headlock,diagonal,cable``); axes not named keep every family.

``--scene`` passes ``barn generate`` scene options to every set it draws, training and test alike (e.g. a margin
between the classes: ``--scene="--through 0.1 0.45 --hard-through 0.1 0.14 --slight -0.05 0 --inside -0.4
-0.05"``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

from freespace.core.errors import FreespaceInputError
from freespace.synth.barn_families import FAMILY_AXES, Families, all_families, parse_families


def _run(cmd: list[str]) -> str:
    print("$ freespace " + " ".join(cmd), file=sys.stderr, flush=True)
    done = subprocess.run([sys.executable, "-m", "freespace", *cmd], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        sys.exit(f"freespace {' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return done.stdout


def held_out(fold: int, axes: Families | None = None) -> dict[str, str]:
    """The family of each axis that fold ``fold`` holds out (axes with too few families: none), from ``axes``
    (default every family of :data:`FAMILY_AXES`)."""
    axes = axes if axes is not None else all_families()
    return {axis: families[fold] for axis, families in axes.items() if fold < len(families)}


def restricted(axes: Families, skip: str = "") -> list[str]:
    """``barn generate --families`` items for the axes of ``axes`` that keep fewer families than
    :data:`FAMILY_AXES`, but ``skip``."""
    return [f"{a}={','.join(f)}" for a, f in axes.items() if a != skip and tuple(f) != FAMILY_AXES[a]]


def _generate(
    out: Path, per_class: int, seed: int, workers: int, families: list[str], hold: list[str], scene: list[str]
) -> Path:
    if not (out / "card.json").is_file():
        cmd = ["barn", "generate", "--per-class", str(per_class), "--out", str(out), "--seed", str(seed)]
        cmd += ["--workers", str(workers), "--test-fraction", "0", *scene]
        if families:
            cmd += ["--families", *families]
        if hold:
            cmd += ["--hold-out", *hold]
        _run(cmd)
    return out


def _eval(checkpoint: Path, data: Path) -> dict:
    return json.loads(
        _run(["collision", "eval", "--checkpoint", str(checkpoint), "--data", str(data), "--split", "all", "--json"])
    )[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", required=True, type=Path, help="working folder (sets, runs, results.json)")
    p.add_argument("--per-class", type=int, default=1000, help="training frames per class and fold")
    p.add_argument("--test-per-class", type=int, default=100, help="test frames per class, axis and fold")
    p.add_argument("--folds", type=int, nargs="+", default=None, help="folds to run (default all)")
    p.add_argument("--model", default="cgmnet", help="collision train --model (default cgmnet)")
    p.add_argument("--seed", type=int, default=500, help="seed of fold 0's training set (fold k: seed + k)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--extra-data", type=Path, nargs="*", default=[], help="other sets every fold's model is measured on"
    )
    p.add_argument("--families", nargs="+", default=None, metavar="AXIS=F1,F2", help="the families the folds draw from")
    p.add_argument("--scene", default="", help="barn generate scene options for every set, one string")
    p.add_argument("train_options", nargs="*", help="after --: options for collision train (e.g. --epochs 16)")
    args = p.parse_args(argv)
    scene = shlex.split(args.scene)
    try:
        axes = parse_families(args.families) if args.families else all_families()
    except FreespaceInputError as e:
        p.error(str(e))
    if axes is None:
        p.error("--families classic has no families to hold out")
    n_folds = max(len(f) for f in axes.values())
    folds = args.folds if args.folds is not None else list(range(n_folds))
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    for fold in folds:
        held = held_out(fold, axes)
        hold = [f"{axis}={family}" for axis, family in held.items()]
        train_dir = args.out / f"fold{fold}_train"
        train = _generate(train_dir, args.per_class, args.seed + fold, args.workers, restricted(axes), hold, scene)
        run = args.out / f"fold{fold}_{args.model}"
        if not (run / "model.json").is_file():
            cmd = ["collision", "train", "--model", args.model, "--data", str(train), "--out", str(run)]
            _run([*cmd, "--threads", str(args.threads), *args.train_options])
        for i, (axis, family) in enumerate(held.items()):
            key = f"{axis}={family}"
            if key in results:
                continue
            # This axis: the held-out family alone; the other axes: the families fold `fold` trained on.
            test = _generate(
                args.out / f"fold{fold}_test_{axis}_{family}",
                args.test_per_class,
                args.seed + 1000 + 10 * fold + i,
                args.workers,
                [key, *restricted(axes, skip=axis)],
                [h for h in hold if not h.startswith(f"{axis}=")],
                scene,
            )
            results[key] = {"fold": fold, **_eval(run, test)}
            results_path.write_text(json.dumps(results, indent=1))
        for name, data in [("classic", None), *((d.name, d) for d in args.extra_data)]:
            key = f"fold{fold}:{name}"
            if key in results:
                continue
            if data is None:
                data = args.out / "classic_test"
                if not (data / "card.json").is_file():
                    _generate(data, args.test_per_class, args.seed + 999, args.workers, ["classic"], [], scene)
            results[key] = {"fold": fold, **_eval(run, data)}
            results_path.write_text(json.dumps(results, indent=1))

    print("| held-out family | fold | frames | accuracy | false alarms (clear frames) |")
    print("|---|---:|---:|---:|---:|")
    worst = None
    for key, r in results.items():
        fa = r.get("false_alarms", {})
        alarms = f"{100 * fa['rate']:.1f} % ({fa['frames']} / {fa['clear_frames']})" if fa else "-"
        print(f"| {key} | {r['fold']} | {r['n']} | {100 * r['accuracy']:.1f} % | {alarms} |")
        if "=" in key and (worst is None or r["accuracy"] < worst[1]):
            worst = (key, r["accuracy"])
    if worst:
        print(f"\nworst held-out family: {worst[0]} at {100 * worst[1]:.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``deepao`` subcommands of the training side (registered by ``deepao.cli``)."""

from __future__ import annotations

import json

from .recipes import SPLITS


def register(sub) -> None:
    ds = sub.add_parser("dataset", help="build and inspect datasets",
                        description="Build datasets of depth/normal/AO triples, or preview one.")
    dsub = ds.add_subparsers(dest="dataset_command", metavar="ACTION")
    dsub.required = True
    b = dsub.add_parser("build", help="build (or resume) a dataset from a recipe",
                        description="Build a dataset from a recipe; resumable: run the same "
                                    "command again to continue a killed build.")
    b.add_argument("--recipe", required=True, help="tiny | default | paper | recipe.json")
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    b.add_argument("--threads", type=int, default=None,
                   help="tracing threads per worker (default: cores / workers)")
    b.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local process pool (default) or a Dask cluster")
    b.add_argument("--assets", default=None,
                   help="assets folder (default $DEEPAO_ASSETS or ../shared/assets)")
    b.add_argument("--shards", type=int, default=None,
                   help="build at most this many missing shards, then stop")
    b.set_defaults(func=_cmd_build, command="dataset build")
    p = dsub.add_parser("preview", help="contact sheet PNG and per-split statistics",
                        description="Write DIR/preview.png (depth, normal, AO rows) and "
                                    "DIR/stats.json, and print the statistics.")
    p.add_argument("folder", help="dataset folder")
    p.add_argument("--out", default=None, help="PNG path (default DIR/preview.png)")
    p.set_defaults(func=_cmd_preview, command="dataset preview")
    c = dsub.add_parser("card", help="a dataset card: per scene kind, pairs, AO histogram, "
                                     "preview (Markdown + PNGs)",
                        description="Write a Markdown dataset card with a labelled preview "
                                    "sheet and per-scene AO histograms beside it.")
    c.add_argument("folder", help="dataset folder (complete: with manifest.json)")
    c.add_argument("--out", required=True, help="Markdown path, e.g. docs/dataset_real.md")
    c.add_argument("--per-scene", type=int, default=24,
                   help="views per scene read for its histogram (default 24)")
    c.set_defaults(func=_cmd_card, command="dataset card")


    t = sub.add_parser("train", help="train the DeepAO network on a dataset",
                       description="Train on DIR's training scenes, validate on its validation "
                                   "scenes; checkpoints, metrics.csv and curve.png go to RUN.")
    t.add_argument("--data", required=True, help="dataset folder (with manifest.json)")
    t.add_argument("--out", required=True, help="run folder")
    t.add_argument("--config", default=None,
                   help="TrainConfig JSON (model: network widths, prior (a classical AO "
                        "input, e.g. {\"method\": \"gtao\", \"preset\": \"low\"}); lr, "
                        "lr_schedule, l1_weight, l2_weight, init (a model to fine-tune), ...)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument("--epochs", type=int, default=None, help="override the config's epochs")
    t.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                   help="auto (default): CUDA when torch sees a GPU, else the CPU. Under "
                        "`torchrun --nproc_per_node N` the N processes train data-parallel "
                        "(gloo on the CPU, NCCL on CUDA)")
    t.set_defaults(func=_cmd_train, command="train")
    e = sub.add_parser("eval", help="evaluate a model on a dataset split",
                       description="SSIM/RMSE/MAE/PSNR per scene and overall, beside the "
                                   "GT-vs-GT ceiling; writes OUT/eval.json and OUT/eval.png.")
    e.add_argument("--model", default=None, help="model file (default: the shipped model)")
    e.add_argument("--data", required=True, help="dataset folder")
    e.add_argument("--split", default="val", choices=SPLITS,
                   help="val: validation scenes; test: a generalisation set (recipe sponza)")
    e.add_argument("--out", default=None, help="report folder (default: DATA/eval)")
    e.add_argument("--ceiling-pairs", type=int, default=8,
                   help="views re-rendered for the GT-vs-GT ceiling (0 = skip)")
    e.add_argument("--assets", default=None, help="assets folder for re-rendering")
    e.add_argument("--baselines", action="store_true",
                   help="also evaluate the calibrated GTAO/HBAO/SSAO/Crytek on the same pairs")
    e.set_defaults(func=_cmd_eval, command="eval")




def _cmd_train(args):
    from .train import TrainConfig, train

    cfg = TrainConfig.load(args.config) if args.config else None
    if args.epochs is not None:
        cfg = cfg or TrainConfig()
        cfg.epochs = args.epochs
    r = train(args.data, args.out, cfg, resume=args.resume, device=args.device)
    if r.get("rank", 0) == 0:
        print(json.dumps(r, indent=1))


def _cmd_eval(args):
    from pathlib import Path

    from .evaluate import evaluate, format_table
    from .infer import shipped_model_path
    from .model import load_model

    model = load_model(args.model or shipped_model_path())
    out = args.out or str(Path(args.data) / "eval")
    r = evaluate(model, args.data, args.split, out, args.ceiling_pairs, args.assets)
    if args.baselines:
        from .evaluate import evaluate_baselines
        r["baselines"] = evaluate_baselines(args.data, args.split)
    from .evaluate import write_report
    write_report(r, out)
    print(format_table(r))
    print(f"wrote {out}/eval.json and {out}/eval.png")


def _cmd_build(args):
    from .dataset import build
    from .recipes import load_recipe

    recipe = load_recipe(args.recipe)
    s = build(recipe, args.out, workers=args.workers, engine=args.engine, assets=args.assets,
              threads=args.threads, shard_limit=args.shards)
    print(f"dataset {recipe.name}: {s['shards_done']}/{s['shards_total']} shards, "
          f"{s['pairs_total']} pairs in {args.out}; this run built {s['pairs_built']} pairs in "
          f"{s['seconds']:.1f} s = {s['pairs_per_hour']:.0f} pairs/hour, "
          f"{s['rays_per_second'] / 1e6:.1f} M rays/s")
    if "manifest" not in s:
        print("incomplete: run the same command again to continue")


def _cmd_card(args):
    from .card import card

    print(f"wrote {card(args.folder, args.out, args.per_scene)}")


def _cmd_preview(args):
    from .preview import preview

    out, stats = preview(args.folder, args.out)
    print(f"wrote {out}")
    print(json.dumps(stats, indent=1))

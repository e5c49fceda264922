"""``deepao`` subcommands of the training side (registered by ``deepao.cli``)."""

from __future__ import annotations

import json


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


def _cmd_preview(args):
    from .preview import preview

    out, stats = preview(args.folder, args.out)
    print(f"wrote {out}")
    print(json.dumps(stats, indent=1))

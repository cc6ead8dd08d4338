"""`vibsand run [SCENE] -o OUT.h5`: run a scene (a built-in name or a TOML path) into HDF5."""
from __future__ import annotations

import math
import shutil
import sys
import textwrap

from vibsand.cli.libs import api, distributed, refine, runner, scene_mod, schema, store, writer
from vibsand.errors import InputError

__all__ = ["register"]


def register(sub) -> None:
    """Add the `run` command's parser to the subparsers `sub`."""
    p = sub.add_parser(
        "run",
        help="run a scene (built-in name or TOML file) and write an HDF5 file",
        description="Run a scene into an HDF5 file. Without SCENE the built-in 'default' scene runs. "
                    "Re-running the same command on an unfinished output resumes it.",
    )
    p.add_argument("scene", nargs="?", default=None, help="built-in scene name or path to a scene TOML (default: 'default')")
    p.add_argument("-o", "--output", default=None, help="output HDF5 file (default: <scene name>.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output instead of resuming it")
    p.add_argument("--device", default=None, help="Warp device, e.g. cpu or cuda:0 (default: the scene's numerics.device)")
    p.add_argument("--batch-size", type=int, default=None, help="members per batch (results do not depend on it)")
    p.add_argument("--threads", type=int, default=None,
                   help="ensembles advancing at once (default: the scene's numerics.threads; 0 there = one per CPU core)")
    p.add_argument("--max-batches", type=int, default=None,
                   help="stop after this many batches; the file stays resumable (for partial runs and tests)")
    p.add_argument("--workers", nargs="?", const="auto", default=None, metavar="N",
                   help="run on a local Dask cluster of N worker processes (no N: one per CPU core, or one per "
                        "GPU with a CUDA device); needs the 'dist' extra; see docs/scale-out.md")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a running Dask cluster: scheduler address (tcp://host:8786) or scheduler file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--check", action="store_true", help="validate the scene, print what would run, run nothing")
    p.add_argument("--list", action="store_true", help="list the built-in scenes and exit")
    p.add_argument("--schema", action="store_true",
                   help="print the JSON Schema of a scene file (for editors; docs/scenes.md) and exit")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    """`vibsand run`: the scene checked, listed or run (vibsand.scan.runner.run_scene), its summary printed."""
    if args.schema:
        sys.stdout.write(schema.schema_text())
        return 0
    if args.list:
        width = min(100, max(60, shutil.get_terminal_size((100, 24)).columns))
        for name in scene_mod.builtin_names():
            sc = scene_mod.parse_scene(scene_mod.builtin_path(name).read_text(encoding="utf-8"), name=name,
                                       origin=f"builtin:{name}")
            print(f"{name:14s} {sc.size:6d} members x {sc.periods:5d} periods")
            print(textwrap.fill(" ".join(sc.description.split()), width, initial_indent="    ",
                                subsequent_indent="    ", break_on_hyphens=False))
        return 0
    scene = api.load_scene(args.scene)
    if args.batch_size is not None and not 1 <= args.batch_size <= 100_000:
        raise InputError("--batch-size", args.batch_size, "allowed range is [1, 100000]")
    if args.max_batches is not None and args.max_batches < 0:
        raise InputError("--max-batches", args.max_batches, "must be >= 0")
    if args.threads is not None and not 1 <= args.threads <= 1024:
        raise InputError("--threads", args.threads, "allowed range is [1, 1024]")
    if args.output is not None:
        if not args.output.strip():
            raise InputError("--output", args.output, "must be a file name (leave -o out for <scene name>.h5)")
        writer.check_name(args.output, "--output")   # an odd name (a folder, a control character, ...): before compute
    if args.device is not None and not args.device.strip():
        raise InputError("--device", args.device, "must be a Warp device name such as cpu or cuda:0")
    out = args.output or f"{scene.name}.h5"
    if args.check:
        dev = args.device or scene.numerics.device
        if args.workers is None and args.scheduler is None:   # a cluster's devices are its workers'
            dev = runner.check_device(dev, "numerics.device" if args.device is None else "--device")
        runner.check_memory(scene)
        runner.check_cost(scene)
        groups = len(set(scene.members.group_keys()))
        print(f"scene {scene.name} ({scene.origin}): {scene.size} members in {groups} ensemble group(s), "
              f"{scene.periods} periods, {scene.n_snapshots} snapshots, ~{scene.output_bytes() / 1e6:.1f} MB "
              f"uncompressed; varying: {', '.join(scene.members.varying) or 'nothing'}; device {dev}")
        if scene.refine is not None:
            lat = refine.Lattice(scene.refine, scene.space)
            sp = ", ".join(f"{n} {lat.spacing(a, lat.levels[a]):.4g}" for a, n in enumerate(scene.refine.parameters))
            n_ctx = scene.space.n_points // math.prod(v.size for v in lat.values)  # other axes' combinations
            print(f"then refined in up to {scene.refine.rounds} rounds to a spacing of {sp}; a uniform grid at that "
                  f"spacing would have {lat.uniform_points() * n_ctx * scene.seeds.repeats} members")
        return 0
    if args.workers is not None or args.scheduler is not None:
        return distributed.cli_run(args, scene, out, " ".join(["vibsand"] + sys.argv[1:]))
    try:
        summary = runner.run_scene(scene, out, device=args.device, overwrite=args.overwrite,
                                   batch_size=args.batch_size, progress=not args.no_progress,
                                   max_batches=args.max_batches, threads=args.threads,
                                   command=" ".join(["vibsand"] + sys.argv[1:]))
    except store.StoreError as e:  # a full disk, the file gone, ...: exit 1, the file stays resumable
        hint = "; members finished so far are kept: rerun to resume" if getattr(e, "resumable", True) else ""
        print(f"vibsand: error: {' '.join(str(e).split())}{hint}", file=sys.stderr)
        return 1
    for line in summary.lines():
        print(line)
    return 0

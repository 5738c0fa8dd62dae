"""``graspsim view FILE.rrd``: open a recording in the rerun viewer in graspsim's layout.

A recording written by ``--rerun`` carries its default blueprint (the layout of
:func:`graspsim.viz.recording.layout`), and the viewer opens it in that layout. An older
recording without one gets the same layout built from its entity paths, written to a
blueprint file (.rbl) that the viewer opens beside it. ``--dry-run`` prints the layout and
the viewer command and starts nothing (a machine without a display).
"""

from __future__ import annotations

from pathlib import Path

from graspsim.commands.helptext import description, example

EXAMPLE = "graspsim view out/reproduce/recording.rrd --dry-run"


def add_parser(sub):
    p = sub.add_parser("view", help="open a rerun recording (.rrd) in the rerun viewer, in graspsim's layout",
                       description=description(__doc__), epilog=example(EXAMPLE))
    p.add_argument("file", type=Path, help="the .rrd file (written by --rerun)")
    p.add_argument("--print-command", action="store_true", help="print the viewer command instead of running it")
    p.add_argument("--dry-run", action="store_true",
                   help="print the layout (tabs, panels and their entities) and the viewer command; start nothing")
    return p


def main(args) -> int:
    import subprocess
    import tempfile

    from graspsim.errors import ConfigError
    from graspsim.viz import recording

    path = args.file
    if not path.is_file():
        raise ConfigError("file", str(path), "allowed: an existing .rrd file")
    if path.suffix != ".rrd":
        raise ConfigError("file", str(path), "allowed: a rerun recording, *.rrd")
    try:
        runs = recording.runs_in(path)
        own = recording.has_blueprint(path)
    except Exception as exc:  # rerun's reader: not a recording it can read
        raise ConfigError("file", str(path), f"allowed: a rerun recording readable by rerun-sdk ({exc})") from None
    dry = args.dry_run or args.print_command
    blueprint_file = None
    if not own and runs:
        blueprint_file = Path(tempfile.gettempdir()) / f"graspsim-{path.stem}.rbl"
        if not dry:
            recording.save_blueprint(blueprint_file, runs, application_id=recording.application_id(path))
    cmd = recording.viewer_command(path, blueprint_file)
    if args.print_command:
        print(" ".join(cmd))
        return 0
    if args.dry_run:
        source = "the recording's own" if own else ("built from its entities" if runs else "none (no graspsim runs)")
        print(f"{path}: {len(runs)} run(s); blueprint: {source}")
        if runs:
            print(recording.describe(runs))
        print("viewer: " + " ".join(cmd))
        return 0
    subprocess.Popen(cmd, start_new_session=True)  # the viewer outlives this command
    print(f"opened {path} in the rerun viewer")
    return 0

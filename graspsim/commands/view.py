"""``graspsim view FILE.rrd``: open a recording in the rerun viewer (the binary shipped with rerun-sdk)."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("view", help="open a rerun recording (.rrd) in the rerun viewer")
    p.add_argument("file", type=Path, help="the .rrd file (written by --rerun)")
    p.add_argument("--print-command", action="store_true", help="print the viewer command instead of running it")
    return p


def main(args) -> int:
    import subprocess

    from graspsim.errors import ConfigError
    from graspsim.viz import recording

    path = args.file
    if not path.is_file():
        raise ConfigError("file", str(path), "allowed: an existing .rrd file")
    if path.suffix != ".rrd":
        raise ConfigError("file", str(path), "allowed: a rerun recording, *.rrd")
    cmd = recording.viewer_command(path)
    if args.print_command:
        print(" ".join(cmd))
        return 0
    subprocess.Popen(cmd, start_new_session=True)  # the viewer outlives this command
    print(f"opened {path} in the rerun viewer")
    return 0

# feedopt_post.py: a FreeCAD CAM (Path) post-processor that re-posts a job's feeds with feedopt.
#
# Part of feedopt (see README.md, "Using feedopt from FreeCAD"). FreeCAD finds post-processors
# by their file name `NAME_post.py` in the user's macro folder; select "feedopt" as the job's
# post-processor and give the arguments below as its post-processor arguments.
"""A FreeCAD Path post-processor that runs FreeCAD's own grbl or LinuxCNC post, then feedopt.

FreeCAD calls `export(objectslist, filename, argstring)`. This module

1. runs FreeCAD's own post for the dialect `--controller` names (grbl or linuxcnc, the default)
   into a temporary folder, with the arguments this post does not know passed on to it;
2. runs the `feedopt` binary on that program: `feedopt optimize --program P --pass all
   --gcode OUT` (the kinematic limits of `--machine`, and the learned models of `--model`), or
   `feedopt repost --program P --model M --logs DIR... --out OUT` when logs of the passes
   already cut are given;
3. checks the result with `feedopt diff --json` (same geometry; with `--keep-feeds`, no feed
   above the program's own) and prints what changed to the report view;
4. writes the re-posted program to `filename` atomically (a temporary file beside it, then a
   rename), so `filename` is either untouched or complete.

Every failure (feedopt missing, a program or machine file feedopt refuses, a base post that
wrote nothing) goes to `FreeCAD.Console.PrintError` with feedopt's own message, which names the
line and column of the block and the reason; then nothing is written and `export` returns
None.
"""

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import tempfile

import FreeCAD

TOOLTIP = """
Re-posts a FreeCAD CAM job with feedopt (pass-to-pass feedrate optimization). It runs FreeCAD's
own grbl or LinuxCNC post-processor, then the feedopt binary on the result, and writes the
program with its F words set by feedopt: within the machine file's kinematic limits, and with a
model store (--model) within the learned contour error and torque bounds. The geometry is
checked to be unchanged. Arguments this post does not know go to the base post.
"""

CONTROLLERS = ("grbl", "linuxcnc")
DEFAULT_CONTROLLER = "linuxcnc"

parser = argparse.ArgumentParser(prog="feedopt", add_help=False)
parser.add_argument(
    "--feedopt",
    default="feedopt",
    metavar="PATH",
    help="the feedopt binary (default: feedopt on PATH)",
)
parser.add_argument(
    "--machine",
    metavar="M.json",
    help="feedopt machine file; its limits section gives the kinematic limits "
    "(default: feedopt's, the paper's Nomad 3)",
)
parser.add_argument(
    "--controller",
    choices=CONTROLLERS,
    help="the controller that runs the program; selects FreeCAD's base post and is passed "
    "to feedopt (default: linuxcnc, not passed)",
)
parser.add_argument(
    "--model",
    metavar="MODEL.json",
    help="feedopt model store from earlier levels; without it only the kinematic limits apply",
)
parser.add_argument(
    "--logs",
    action="append",
    metavar="DIR",
    help="logs of the passes already cut (repeatable); with --model, feedopt repost learns "
    "them and re-posts the passes still to come",
)
feeds = parser.add_mutually_exclusive_group()
feeds.add_argument(
    "--keep-feeds",
    action="store_true",
    help="never raise a block's feed above the program's own (refused if feedopt raised one)",
)
feeds.add_argument(
    "--raise-feeds",
    action="store_true",
    help="let feedopt raise feeds up to the kinematic limits (passed to feedopt)",
)
parser.add_argument("--help", action="store_true", help="print these arguments and the base post's")

TOOLTIP_ARGS = (
    parser.format_help()
    + "\nAny other argument is passed to FreeCAD's base post (grbl or linuxcnc).\n"
)


class PostError(Exception):
    """A failure to report in FreeCAD's report view; nothing is written."""


class ArgumentError(Exception):
    """argparse's complaint about the argstring."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise ArgumentError(message)


def _parse(argstring):
    """The post's options and the arguments left for the base post."""
    strict = _Parser(prog="feedopt", add_help=False, parents=[parser])
    try:
        return strict.parse_known_args(shlex.split(argstring or ""))
    except ValueError as e:  # shlex: an unclosed quote
        raise ArgumentError(str(e))


def _message(text):
    FreeCAD.Console.PrintMessage("feedopt: " + text + "\n")


def _warning(text):
    FreeCAD.Console.PrintWarning("feedopt: " + text + "\n")


def _error(text):
    FreeCAD.Console.PrintError("feedopt: " + text + "\n")


def _base_post(controller):
    """FreeCAD's own post-processor module for the dialect (0.20 and 0.21+ layouts)."""
    try:
        from PathScripts.PathPostProcessor import PostProcessor
    except ImportError:
        from Path.Post.Processor import PostProcessor
    return PostProcessor.load(controller)


def _run_base_post(controller, objectslist, program, base_args):
    """FreeCAD's own post of the job into `program`; the editor dialog is never shown (the
    program is not final yet)."""
    args = shlex.join(base_args + ["--no-show-editor"])
    try:
        _base_post(controller).export(objectslist, program, args)
    except SystemExit:
        # argparse exits on an argument the base post does not know.
        raise PostError(
            "FreeCAD's %s post refused its arguments `%s`" % (controller, shlex.join(base_args))
        )
    if not os.path.isfile(program) or os.path.getsize(program) == 0:
        raise PostError(
            "FreeCAD's %s post wrote no program (arguments `%s`)"
            % (controller, shlex.join(base_args))
        )


def _resolve_binary(name):
    found = shutil.which(name)
    if found is None:
        raise PostError(
            "cannot find the feedopt binary `%s`: install feedopt (cargo install --path .) "
            "or give its path with --feedopt PATH" % name
        )
    return found


def _feedopt_command(opts, binary, program, out):
    """The feedopt command line for these options, without the optional flags."""
    if opts.logs:
        cmd = [binary, "repost", "--program", program, "--model", opts.model, "--out", out]
        cmd += ["--logs"] + opts.logs
    else:
        cmd = [binary, "optimize", "--program", program, "--pass", "all", "--gcode", out]
        if opts.model:
            cmd += ["--model", opts.model]
    if opts.machine:
        cmd += ["--machine", opts.machine]
    return cmd


def _optional_flags(opts):
    """The flags only newer feedopt binaries know, each only when the user asked for it; a
    binary that refuses one as unknown gets the command again without it (`run_feedopt`)."""
    flags = []
    if opts.controller:
        flags.append(["--controller", opts.controller])
    if opts.raise_feeds:
        flags.append(["--raise-feeds"])
    return flags


_UNKNOWN = re.compile(r"unexpected argument '(--[a-z-]+)'")


def run_feedopt(cmd, optional, shown_name, program):
    """Runs feedopt; an optional flag it does not know is dropped, with a warning, and the
    command run again. Returns feedopt's standard error; raises PostError on failure."""
    optional = list(optional)
    while True:
        full = cmd + [word for flag in optional for word in flag]
        try:
            done = subprocess.run(full, capture_output=True, encoding="utf-8", errors="replace")
        except OSError as e:
            raise PostError("cannot run %s: %s" % (cmd[0], e))
        stderr = done.stderr.replace(program, shown_name)
        if done.returncode == 0:
            return stderr
        unknown = _UNKNOWN.search(stderr)
        dropped = [f for f in optional if unknown and f[0] == unknown.group(1)]
        if not dropped:
            raise PostError(
                "feedopt failed (exit status %d):\n%s" % (done.returncode, stderr.rstrip())
            )
        optional.remove(dropped[0])
        _warning(
            "this feedopt (%s) does not know %s, an option of newer versions; re-posted "
            "without it%s"
            % (
                cmd[0],
                dropped[0][0],
                {
                    "--raise-feeds": " (older versions raise feeds up to the kinematic "
                    "limits by default)",
                    "--controller": " (the feeds were planned without a controller model)",
                }.get(dropped[0][0], ""),
            )
        )


def _check_result(binary, program, out, opts, shown_name):
    """`feedopt diff --json`: the same geometry, and with --keep-feeds no raised feed.
    Returns the diff's summary line."""
    done = subprocess.run(
        [binary, "diff", "--json", program, out],
        capture_output=True,
        encoding="utf-8",
        errors="replace",
    )
    if done.returncode != 0:
        raise PostError(
            "the re-posted program does not cut the same geometry as the base post's:\n%s"
            % (done.stdout + done.stderr).replace(program, shown_name).rstrip()
        )
    try:
        diff = json.loads(done.stdout)
        changes = diff["feed_changes"]
        total_a = diff["time"]["a"]["total_s"]
        total_b = diff["time"]["b"]["total_s"]
    except (ValueError, KeyError, TypeError) as e:
        raise PostError("cannot read feedopt diff --json output: %s" % e)
    raised = [c for c in changes if c["new_mm_min"] > c["old_mm_min"] * (1 + 1e-6)]
    if opts.keep_feeds and raised:
        c = raised[0]
        raise PostError(
            "--keep-feeds: feedopt raised %d feeds above the program's own, the first on "
            "line %d of %s (%.1f -> %.1f mm/min); drop --keep-feeds to accept raised feeds"
            % (len(raised), c["a_line"], shown_name, c["old_mm_min"], c["new_mm_min"])
        )
    return "%d feeds changed (%d raised); cycle time %.1f s -> %.1f s (feedopt's planner)" % (
        len(changes),
        len(raised),
        total_a,
        total_b,
    )


def _write_atomically(filename, data):
    """Writes the bytes `data` to `filename` by a temporary file in the same folder and a
    rename, so `filename` is either untouched or complete."""
    folder = os.path.dirname(os.path.abspath(filename))
    fd, tmp = tempfile.mkstemp(prefix=".feedopt-", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, filename)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _check_options(opts):
    """Refuses --logs without --model; makes the paths absolute (feedopt names a missing or
    refused file itself)."""
    if opts.logs and not opts.model:
        raise PostError("--logs needs --model (the store the logs are learned into)")

    def absolute(path):
        return os.path.abspath(os.path.expanduser(path)) if path else path

    opts.machine = absolute(opts.machine)
    opts.model = absolute(opts.model)
    opts.logs = [absolute(p) for p in opts.logs or []]


def _repost(objectslist, filename, opts, base_args):
    """The whole post; returns the re-posted program's text."""
    _check_options(opts)
    binary = _resolve_binary(opts.feedopt)
    controller = opts.controller or DEFAULT_CONTROLLER
    with tempfile.TemporaryDirectory(prefix="feedopt-post-") as tmp:
        program = os.path.join(tmp, "freecad_%s.nc" % controller)
        out = os.path.join(tmp, "feedopt.nc")
        shown_name = "<FreeCAD %s post of %s>" % (controller, os.path.basename(filename))
        _run_base_post(controller, objectslist, program, base_args)
        cmd = _feedopt_command(opts, binary, program, out)
        log = run_feedopt(cmd, _optional_flags(opts), shown_name, program)
        for line in log.splitlines():
            _message(line)
        summary = _check_result(binary, program, out, opts, shown_name)
        with open(out, "rb") as f:
            program_bytes = f.read()
    machine = opts.machine or "feedopt's default machine"
    if opts.model:
        _message("the learned bounds of %s and the limits of %s applied" % (opts.model, machine))
    else:
        _message("no model given (--model): only the kinematic limits of %s applied" % machine)
    _message(summary)
    if filename != "-":
        _write_atomically(filename, program_bytes)
        _message("wrote " + filename)
    return program_bytes.decode("utf-8", errors="replace")


def _print_help(controller):
    """This post's arguments and those of the base post it would run."""
    base = getattr(_base_post(controller), "tooltipArgs", None) or ""
    FreeCAD.Console.PrintMessage(
        TOOLTIP_ARGS + "\nFreeCAD's %s post takes:\n%s\n" % (controller, base)
    )


def export(objectslist, filename, argstring):
    """FreeCAD's post-processor entry point. Returns the program text, or None on failure
    (reported in the report view, nothing written)."""
    try:
        opts, base_args = _parse(argstring)
    except ArgumentError as e:
        _error("bad post-processor arguments: %s\n%s" % (e, TOOLTIP_ARGS))
        return None
    if opts.help:
        _print_help(opts.controller or DEFAULT_CONTROLLER)
        return None
    try:
        return _repost(objectslist, filename, opts, base_args)
    except PostError as e:
        _error("%s\nnothing written to %s" % (e, filename))
        return None
    except OSError as e:
        _error("%s\nnothing written to %s" % (e, filename))
        return None

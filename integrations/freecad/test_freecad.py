# The real-FreeCAD test of feedopt_post.py, run headless by `freecadcmd`:
#
#     FEEDOPT_BIN=target/debug/feedopt FEEDOPT_TEST_DIR=/tmp/x HOME=/tmp/x/home \
#         freecadcmd integrations/freecad/test_freecad.py
#
# tests/all/freecad.rs runs it (and skips it when freecadcmd is missing, unless
# FEEDOPT_REQUIRE_FREECAD=1). It builds a pocketed plate, a CAM job with a profile of the outer
# contour at three depths, installs feedopt_post.py as a user would (into FreeCAD's macro
# folder), posts the job through it in both dialects and checks the results with feedopt
# itself. The console messages of the error cases go to freecadcmd's standard error, which the
# Rust test checks. freecadcmd exits 0 after an uncaught exception, so every failure ends in
# `sys.exit(1)`; the last line on success is "freecad: N passed, 0 failed".
"""Headless FreeCAD test of the feedopt post-processor."""

import json
import os
import re
import shutil
import subprocess
import sys
import traceback

import FreeCAD
import Part

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
NOMAD3 = os.path.join(REPO, "samples", "nomad3.json")
BIN = os.environ.get("FEEDOPT_BIN", "feedopt")
OUT = os.environ.get("FEEDOPT_TEST_DIR", "/tmp/feedopt-freecad")

# The job's feeds, mm/min: the cutting feed is above the Nomad 3's F_max (15 mm/s = 900
# mm/min), so feedopt must lower it whatever its policy on raising feeds.
HORIZ_FEED_MM_MIN = 1500.0
VERT_FEED_MM_MIN = 300.0
PASSED = []


def check(name, condition, detail=""):
    if not condition:
        raise AssertionError("%s: %s" % (name, detail))
    PASSED.append(name)
    print("freecad: ok: " + name)


def feedopt(*args):
    return subprocess.run([BIN] + list(args), capture_output=True, encoding="utf-8")


def feedopt_knows(command, flag):
    return flag in feedopt(command, "--help").stdout


def build_job():
    """A 60 x 40 x 10 mm plate (top at Z 0) with a 30 x 20 x 4 mm pocket, and a job whose
    profile operation cuts the outer contour at Z -2, -4 and -6 with a 1/8 inch end mill."""
    from PathScripts import PathJob, PathProfile

    doc = FreeCAD.newDocument("plate")
    plate = Part.makeBox(60, 40, 10, FreeCAD.Vector(0, 0, -10))
    pocket = Part.makeBox(30, 20, 4, FreeCAD.Vector(15, 10, -4))
    body = doc.addObject("Part::Feature", "Plate")
    body.Shape = plate.cut(pocket)
    doc.recompute()
    job = PathJob.Create("Job", [body])
    tc = job.Tools.Group[0]
    tc.HorizFeed = FreeCAD.Units.Quantity("%g mm/min" % HORIZ_FEED_MM_MIN)
    tc.VertFeed = FreeCAD.Units.Quantity("%g mm/min" % VERT_FEED_MM_MIN)
    tc.SpindleSpeed = 10000
    tc.Tool.Diameter = 3.175
    op = PathProfile.Create("Profile")
    # The depths are bound to the setup sheet by expressions until these are cleared.
    for prop in ("StartDepth", "FinalDepth", "StepDown", "SafeHeight", "ClearanceHeight"):
        op.setExpression(prop, None)
    op.StartDepth, op.FinalDepth, op.StepDown = 0, -6, 2
    op.SafeHeight, op.ClearanceHeight = 3, 5
    doc.recompute()
    return doc, job, tc, [tc, op]


def install_plugin():
    """As README says: copy feedopt_post.py into FreeCAD's macro folder."""
    from PathScripts import PathPreferences

    macro = FreeCAD.getUserMacroDir()
    os.makedirs(macro, exist_ok=True)
    shutil.copy(os.path.join(HERE, "feedopt_post.py"), macro)
    check(
        "FreeCAD lists the installed post",
        "feedopt" in PathPreferences.allAvailablePostProcessors(),
        str(PathPreferences.allAvailablePostProcessors()),
    )


def post(name, objects, filename, args=""):
    from PathScripts.PathPostProcessor import PostProcessor

    return PostProcessor.load(name).export(objects, filename, args)


def f_words(path):
    """The F values of a program, in order (mm/min: the posts write G21)."""
    with open(path) as f:
        return [float(m) for m in re.findall(r"F(-?[0-9.]+)", f.read())]


def diff_json(a, b):
    done = feedopt("diff", "--json", a, b)
    check("feedopt diff reads %s" % os.path.basename(b), done.returncode in (0, 1), done.stderr)
    return json.loads(done.stdout)


def machine_file(name, feed_mm_s):
    """nomad3.json with another feed limit."""
    with open(NOMAD3) as f:
        machine = json.load(f)
    machine["limits"]["feed_mm_s"] = feed_mm_s
    path = os.path.join(OUT, name)
    with open(path, "w") as f:
        json.dump(machine, f)
    return path


def direct_run(orig, machine, controller, out):
    """What the post should match: feedopt optimize on FreeCAD's own post output."""
    args = ["optimize", "--program", orig, "--pass", "all", "--gcode", out]
    args += ["--machine", machine]
    if controller and feedopt_knows("optimize", "--controller"):
        args += ["--controller", controller]
    done = feedopt(*args)
    check("direct feedopt run on %s" % os.path.basename(orig), done.returncode == 0, done.stderr)
    return out


def check_dialect(objects, dialect, controller_arg):
    """Posts the job through FreeCAD's own post and through feedopt_post; same geometry,
    F words within the machine's F_max and equal to a direct feedopt run's."""
    orig = os.path.join(OUT, "freecad_%s.nc" % dialect)
    post(dialect, objects, orig, "--no-show-editor")
    out = os.path.join(OUT, "feedopt_%s.nc" % dialect)
    # --no-header is the base post's own argument: passed through to it.
    args = "--feedopt %s --machine %s%s --no-header" % (BIN, NOMAD3, controller_arg)
    text = post("feedopt", objects, out, args)
    check(dialect + ": output exists", os.path.isfile(out) and text is not None)
    with open(orig) as f:
        header = "(Exported by FreeCAD)" in f.read()
    check(dialect + ": base post's own argument passed", header and "(Exported" not in text)
    d = diff_json(orig, out)
    check(dialect + ": same geometry as FreeCAD's post", d["same_geometry"], str(d))
    check(dialect + ": F words changed", len(d["feed_changes"]) > 0)
    f_max = 15.0 * 60.0
    check(dialect + ": every F within F_max", max(f_words(out)) <= f_max + 0.05)
    direct = direct_run(orig, NOMAD3, dialect if controller_arg else None, out + ".direct")
    check(dialect + ": F words as feedopt's own run", f_words(out) == f_words(direct))
    slow = machine_file("slow_%s.json" % dialect, 5.0)
    slow_out = os.path.join(OUT, "feedopt_%s_slow.nc" % dialect)
    post("feedopt", objects, slow_out, "--feedopt %s --machine %s%s" % (BIN, slow, controller_arg))
    slow_f = f_words(slow_out)
    check(dialect + ": slower machine, F within 300 mm/min", max(slow_f) <= 300.0 + 0.05)
    check(dialect + ": slower machine, other F words", slow_f != f_words(out))
    direct = direct_run(orig, slow, dialect if controller_arg else None, slow_out + ".direct")
    check(dialect + ": slower machine as feedopt's own run", slow_f == f_words(direct))
    return orig


def check_errors(objects):
    """A machine file and a program feedopt refuses, a missing binary and bad arguments:
    export returns None, nothing is written and an existing output is kept as it was. The
    Rust test finds the messages on standard error."""
    bad = machine_file("bad_limit.json", -3.0)
    out = os.path.join(OUT, "error_new.nc")
    r = post("feedopt", objects, out, "--feedopt %s --machine %s" % (BIN, bad))
    check("bad limit: export returns None", r is None)
    check("bad limit: no output written", not os.path.exists(out))
    # A program feedopt refuses: the base post's preamble (passed through) has an arc whose
    # end is off its circle. The message names the block; see tests/all/freecad.rs.
    out = os.path.join(OUT, "error_arc.nc")
    arc = "--preamble 'G17 G90\nG0 X0 Y0 Z5\nG1 Z-1 F100\nG2 X10 Y0 I3 J0'"
    r = post("feedopt", objects, out, "--feedopt %s %s" % (BIN, arc))
    check("refused program: export returns None", r is None)
    check("refused program: no output written", not os.path.exists(out))
    kept = os.path.join(OUT, "error_kept.nc")
    with open(kept, "w") as f:
        f.write("(an earlier program)\n")
    r = post("feedopt", objects, kept, "--feedopt %s/no-such-feedopt" % OUT)
    check("missing binary: export returns None", r is None)
    with open(kept) as f:
        check("missing binary: earlier output untouched", f.read() == "(an earlier program)\n")
    for name, args in (
        ("unknown controller", "--controller fanuc"),
        ("argument the base post does not know", "--no-such-argument"),
        ("--logs without --model", "--logs %s" % OUT),
        ("--keep-feeds with --raise-feeds", "--keep-feeds --raise-feeds"),
        ("--help", "--help"),
    ):
        out = os.path.join(OUT, "error_args.nc")
        r = post("feedopt", objects, out, "--feedopt %s %s" % (BIN, args))
        check(name + ": export returns None", r is None)
        check(name + ": no output written", not os.path.exists(out))
    leftovers = [n for n in os.listdir(OUT) if n.startswith(".feedopt-")]
    check("no temporary files left", not leftovers, str(leftovers))


def check_feed_policy(doc, tc, objects):
    """--keep-feeds and --raise-feeds on a job whose feed (300 mm/min) is below F_max."""
    tc.HorizFeed = FreeCAD.Units.Quantity("300 mm/min")
    doc.recompute()
    orig = os.path.join(OUT, "freecad_slow_feed.nc")
    post("linuxcnc", objects, orig, "--no-show-editor")
    base = "--feedopt %s --machine %s " % (BIN, NOMAD3)
    raised = os.path.join(OUT, "raise.nc")
    post("feedopt", objects, raised, base + "--raise-feeds")
    d = diff_json(orig, raised)
    check("--raise-feeds: same geometry", d["same_geometry"])
    ups = [c for c in d["feed_changes"] if c["new_mm_min"] > c["old_mm_min"]]
    check("--raise-feeds: some feed raised", len(ups) > 0, str(d["feed_changes"]))
    kept = os.path.join(OUT, "keep.nc")
    r = post("feedopt", objects, kept, base + "--keep-feeds")
    if feedopt_knows("optimize", "--raise-feeds"):
        d = diff_json(orig, kept)
        ups = [c for c in d["feed_changes"] if c["new_mm_min"] > c["old_mm_min"] * 1.000001]
        check("--keep-feeds: no feed raised", r is not None and not ups, str(ups))
    else:
        # This feedopt raises feeds by default: the post refuses rather than break its word.
        check("--keep-feeds with a raising feedopt: refused", r is None)
        check("--keep-feeds with a raising feedopt: nothing written", not os.path.exists(kept))
    tc.HorizFeed = FreeCAD.Units.Quantity("%g mm/min" % HORIZ_FEED_MM_MIN)
    doc.recompute()


SHIM = """#!/usr/bin/env python3
# Logs its command line, then runs feedopt without the options only newer versions know.
import os, sys
args = sys.argv[1:]
with open(%r, "a") as f:
    f.write(" ".join(args) + "\\n")
for flag, n in (("--controller", 2), ("--raise-feeds", 1)):
    if flag in args:
        i = args.index(flag)
        del args[i : i + n]
os.execv(%r, [%r] + args)
"""


def check_flags_sent(objects):
    """The post passes --controller and --raise-feeds to feedopt exactly when asked; a shim
    logs what it is given (and hides both from this feedopt, which may not know them)."""
    log = os.path.join(OUT, "shim.log")
    shim = os.path.join(OUT, "feedopt-shim")
    with open(shim, "w") as f:
        f.write(SHIM % (log, BIN, BIN))
    os.chmod(shim, 0o755)
    out = os.path.join(OUT, "shim.nc")
    cases = (("", []), (" --controller grbl --raise-feeds", ["--controller grbl", "--raise-feeds"]))
    for args, sent in cases:
        if os.path.exists(log):
            os.remove(log)
        post("feedopt", objects, out, "--feedopt %s --machine %s%s" % (shim, NOMAD3, args))
        with open(log) as f:
            optimize = [l for l in f if l.startswith("optimize ")]
        check("flags%s: one optimize call" % args, len(optimize) == 1, str(optimize))
        for flag in ("--controller", "--raise-feeds"):
            asked = any(s.startswith(flag) for s in sent)
            check("flags%s: %s sent only if asked" % (args, flag), (flag in optimize[0]) == asked)
        for s_ in sent:
            check("flags%s: `%s` sent" % (args, s_), s_ in optimize[0], optimize[0])


def check_job_output(job, objects, orig):
    """The way the GUI's Post command runs a job: the job names the post, its arguments and
    the output file (Job editor, Output tab), and FreeCAD's own command calls the post."""
    from PathScripts import PathPost

    out = os.path.join(OUT, "job_output.nc")
    job.PostProcessor = "feedopt"
    job.PostProcessorArgs = "--feedopt %s --machine %s" % (BIN, NOMAD3)
    job.PostProcessorOutputFile = out
    failed, text, filename = PathPost.CommandPathPost().exportObjectsWith(objects, job)
    check("job's post: FreeCAD's command ran feedopt", not failed and filename == out)
    check("job's post: output exists", text is not None and os.path.isfile(out))
    check("job's post: same geometry", diff_json(orig, out)["same_geometry"])
    same = f_words(out) == f_words(os.path.join(OUT, "feedopt_linuxcnc.nc"))
    check("job's post: F words as posting the objects directly", same)


def check_repost(objects, orig):
    """The repost workflow: the twin cuts level 1 (pass 0) at 40 %; the post learns its log
    and re-posts the two levels still to come."""
    logs = os.path.join(OUT, "logs")
    args = ["simulate", "--machine", NOMAD3, "--program", orig, "--pass", "0"]
    done = feedopt(*args, "--feed-percent", "40", "--out", logs)
    check("twin log of level 1", done.returncode == 0, done.stderr)
    model = os.path.join(OUT, "model.json")
    out = os.path.join(OUT, "repost.nc")
    args = "--feedopt %s --machine %s --model %s --logs %s" % (BIN, NOMAD3, model, logs)
    text = post("feedopt", objects, out, args)
    check("repost: output exists", text is not None and os.path.isfile(out))
    check("repost: model store written", os.path.isfile(model))
    d = diff_json(orig, out)
    check("repost: same geometry", d["same_geometry"], str(d))
    with open(orig) as f:
        level1_lines = [i + 1 for i, l in enumerate(f) if "Z-2.000" in l]
    changed = {c["a_line"] for c in d["feed_changes"]}
    # Level 1 is cut already: its blocks are not re-posted, only clamped to F_max (the
    # program's F1500 is over the Nomad 3's 900 mm/min).
    level1 = [c for c in d["feed_changes"] if c["a_line"] in set(level1_lines)]
    check(
        "repost: level 1 (already cut) only clamped to F_max",
        all(abs(c["new_mm_min"] - 900.0) < 1e-6 for c in level1),
        str(level1),
    )
    check("repost: later levels re-posted", len(changed) > 0)
    # The store now holds level 1's log: --model alone runs feedopt optimize with it.
    out = os.path.join(OUT, "model.nc")
    text = post(
        "feedopt", objects, out, "--feedopt %s --machine %s --model %s" % (BIN, NOMAD3, model)
    )
    check("--model: output exists", text is not None and os.path.isfile(out))
    check("--model: same geometry", diff_json(orig, out)["same_geometry"])
    # The learned bounds may allow F_max everywhere on this light cut: then the fit keeps
    # the program's feeds clamped to it, as without a model; never more.
    check("--model: every F within F_max", all(f <= 900.0 + 1e-6 for f in f_words(out)))


def main():
    os.makedirs(OUT, exist_ok=True)
    # Installed before the job is made, as a user would: a job lists the posts there were.
    install_plugin()
    doc, job, tc, objects = build_job()
    check_dialect(objects, "grbl", " --controller grbl")
    orig = check_dialect(objects, "linuxcnc", "")
    check_errors(objects)
    check_feed_policy(doc, tc, objects)
    check_flags_sent(objects)
    check_job_output(job, objects, orig)
    check_repost(objects, orig)
    print("freecad: %d passed, 0 failed" % len(PASSED))


try:
    main()
except BaseException:
    traceback.print_exc()
    print("freecad: %d passed, 1 failed" % len(PASSED))
    sys.exit(1)
sys.exit(0)

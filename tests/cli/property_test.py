#!/usr/bin/env python3
"""Command-line property test (issue 22): random invocations of every `trocar` subcommand.

Each invocation gives some of the subcommand's options (read from its own --help, so a new option
is covered without editing this file) values drawn from a pool of bad ones (NaN, Inf, negative,
zero, huge, empty, junk, a directory, an input file, a missing file) and plausible ones. The
property: the exit status is 0, 1 or 2 (never a signal); the run ends within the time and memory
bound; an invocation that fails leaves nothing in its own working folder (where its outputs and
their temporary siblings go); no input is ever modified. Run lengths are kept short where the value is plausible (at most 3
frames or 0.3 s of task), so that the time bound measures refusals, not long valid runs.

Usage: property_test.py TROCAR SHARED_DATA [--n N] [--seed S] [--jobs J]
       (run from the project root; N defaults to $TROCAR_CLI_PROPERTY_N or 300)
"""
import argparse
import concurrent.futures
import hashlib
import os
import random
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time

TIME_BOUND_S = 60.0
MEMORY_BOUND = 4 << 30

BAD_NUMBERS = ["nan", "-nan", "inf", "-inf", "1e308", "-1e308", "1e999", "1e-308", "-1", "0", "-0",
               "99999999999999999999", "2147483648", "", "abc", "0x10", "1,2", "1e5", "-1e5"]
BAD_VECTORS = ["nan,0,1", "inf,0,0", "1e308,0,1", "0,0", "0,0,0,0", "a,b,c", "", "0,0,0", "-1e6,0,0"]


def parse_help(trocar, sub):
    """(positionals, options) of a subcommand from its --help: [(name, type)]."""
    text = subprocess.run([trocar] + sub + ["--help"], capture_output=True, text=True).stdout
    positionals, options, section = [], [], None
    for line in text.splitlines():
        if line.startswith("Positionals:"):
            section = "pos"
            continue
        if line.startswith("Options:"):
            section = "opt"
            continue
        if line.startswith("Subcommands:"):
            section = None
        m = re.match(r"^  (--?[\w-]+(?:,--[\w-]+)?|[a-z][\w-]*)(?: (\S+(?: x \d+)?))?", line)
        if not m or section is None:
            continue
        name, typ = m.group(1), (m.group(2) or "FLAG")
        if name.startswith("-h"):
            continue
        name = name.split(",")[-1]
        typ = typ.split("=")[0].split(":")[0]
        (positionals if section == "pos" else options).append((name, typ))
    return positionals, options


class Pools:
    """Input files (copies: a run must not change them) and fresh output paths."""

    def __init__(self, root, shared):
        self.root = root
        sc = os.path.join(shared, "scared_ds1_kf1")
        self.inputs = {}
        def put(key, src, name=None):
            dst = os.path.join(root, "in", name or os.path.basename(src))
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            (shutil.copytree if os.path.isdir(src) else shutil.copy)(src, dst)
            self.inputs[key] = dst
        put("left", os.path.join(sc, "Left_Image.png"))
        put("right", os.path.join(sc, "Right_Image.png"))
        put("calib", os.path.join(sc, "calib_ds1_kf1_test_calib.json"))
        put("map", os.path.join(shared, "octomap", "geb079.bt"))
        put("modulate", "tests/data/modulate/instrument_crossing.json")
        put("dtr", "tests/data/dtr/appro.json")
        put("scenario", "datasets/scenarios/bladder_pushing.yaml")
        put("arm", "datasets/dvrk/kinematic_PSM.json")
        put("tool", "datasets/dvrk/tool_LARGE_NEEDLE_DRIVER_400006.json")
        put("imagelist", os.path.join(shared, "opencv_stereo_calib"), "opencv_stereo_calib")
        self.inputs["imagelist"] = os.path.join(self.inputs["imagelist"], "stereo_calib.xml")
        put("regress", "tests/data/depthmaps", "depthmaps")
        self.empty = os.path.join(root, "in", "empty.json")
        open(self.empty, "w").close()
        self.adir = os.path.join(root, "in", "adir")
        os.makedirs(self.adir)
        self.missing = os.path.join(root, "in", "missing.json")
        # Existing files that are nobody's input, given as outputs (overwriting them is allowed).
        os.makedirs(os.path.join(root, "victims"))
        self.victim_png = os.path.join(root, "victims", "v.png")
        self.victim_json = os.path.join(root, "victims", "v.json")
        self.victim_dir = os.path.join(root, "victims", "vdir")
        os.makedirs(self.victim_dir)
        shutil.copy(self.inputs["left"], self.victim_png)
        shutil.copy(self.inputs["calib"], self.victim_json)
        self.current = 0

    def record(self, trocar):
        rec = os.path.join(self.root, "in", "rec")
        subprocess.run([trocar, "sim", "render", "--frames", "3", "--out", rec], capture_output=True, check=True)
        self.inputs["rec"] = rec
        scenes = os.path.join(self.root, "in", "scenes")
        os.makedirs(scenes)
        shutil.copy(self.inputs["scenario"], scenes)
        self.inputs["scenes"] = scenes
        cfg = os.path.join(self.root, "in", "online.yaml")
        with open(cfg, "w") as f:
            f.write("source: {kind: replay, sequence: %s}\nduration_s: 0.3\nworking_width: 160\n" % rec)
        self.inputs["online"] = cfg

    def work_dir(self, i):
        """Invocation i's own folder: its working directory, where its fresh outputs go."""
        return os.path.join(self.root, "out", "i%05d" % i)

    def fresh_out(self, ext=""):
        return os.path.join(self.work_dir(self.current), "o" + ext)

    def snapshot(self):
        """Every input file and folder entry with its size, mtime and content hash."""
        snap = {}
        for top, dirs, files in os.walk(os.path.join(self.root, "in")):
            for f in files + dirs:
                p = os.path.join(top, f)
                st = os.lstat(p)
                digest = ""
                if os.path.isfile(p):
                    with open(p, "rb") as fh:
                        digest = hashlib.sha1(fh.read()).hexdigest()
                snap[p] = (st.st_size, digest)
        return snap


# What a plausible value of each option is, by name; its input-file pool, by name.
GOOD = {"--frames": "2", "--start": "0", "--max-duration": "0.3", "--working-width": "160",
        "--render-width": "160", "--map-resolution": "0.004", "--latency": "0.02", "--n-theta": "30",
        "--n-phi": "60", "--theta-max-deg": "60", "--r-tool": "0.003", "--r-max": "0.2", "--repeat": "2",
        "--rcm": "0,0,1", "--axis": "0,0,-1", "--min-depth": "0.03", "--max-frames": "2",
        "--overlay-every": "1", "--checkpoint-every": "1", "--jobs": "1", "--n": "2", "--seed": "3",
        "--board-cols": "9", "--board-rows": "6", "--square": "0.025", "--clock": "sim",
        "--profile": "fast", "--width": "320"}
INPUT_OF = {"--left": "left", "--right": "right", "--calib": "calib", "--map": "map", "--arm": "arm",
            "--tool": "tool", "--list": "imagelist", "--config": "online", "--task": "scenario",
            "--capsules": "modulate", "--base": "scenario", "--suite": "regress"}
POSITIONAL_INPUT = {("modulate", "scene"): "modulate", ("dtr", "scene"): "dtr", ("sim render", "scenario"): "scenario",
                    ("demo", "scenario"): "scenario", ("offline", "sequence"): "rec", ("to-bag", "sequence"): "rec",
                    ("bench closed-loop", "scenes"): "scenes", ("depthmap-regress", "suite"): "regress"}
OUTPUT_NAMES = {"--out", "bag"}
# Options whose plausible values are required to keep a valid run short.
SHORT = {"demo": ["--max-duration", "0.3", "--working-width", "160"], "sim render": ["--frames", "2"],
         "offline": ["--working-width", "160", "--max-frames", "2"],
         "bench closed-loop": ["--max-duration", "0.3", "--jobs", "1"]}


def draw(rng, pools, sub, name, typ):
    """A value for one option or positional: bad most of the time, plausible otherwise."""
    key = " ".join(sub)
    if name in OUTPUT_NAMES or name == "out":
        r = rng.random()
        if r < 0.7:
            return pools.fresh_out(rng.choice(["", ".tiff", ".png", ".yaml", ".json", ".bag"])), True
        return rng.choice([pools.victim_dir, pools.victim_png, pools.victim_json, ""]), False
    inp = POSITIONAL_INPUT.get((key, name)) or INPUT_OF.get(name)
    if inp or typ == "TEXT":
        r = rng.random()
        if inp and r < 0.45:
            return pools.inputs[inp], False
        return rng.choice([pools.adir, pools.empty, pools.missing, "", "/dev/zero", "/dev/null",
                           pools.inputs["left"], pools.inputs["map"], pools.inputs["scenario"]]), False
    if "x 3" in typ:
        return (GOOD.get(name, "0,0,1") if rng.random() < 0.3 else rng.choice(BAD_VECTORS)), False
    if rng.random() < 0.3 and name in GOOD:
        return GOOD[name], False
    return rng.choice(BAD_NUMBERS), False


def build_invocation(rng, pools, i, sub, spec):
    positionals, options = spec
    pools.current = i
    args, outs = [], []
    for name, typ in positionals:
        if "REQUIRED" in typ or rng.random() < 0.7:
            v, fresh = draw(rng, pools, sub, name, typ)
            args.append(v)
            if fresh:
                outs.append(v)
    for name, typ in options:
        if typ == "FLAG":
            # (--update-golden rewrites its input suite on purpose: not an input a run may not change)
            if name != "--update-golden" and rng.random() < 0.2:
                args.append(name)
            continue
        required = "REQUIRED" in typ
        if required or rng.random() < 0.35:
            v, fresh = draw(rng, pools, sub, name, typ)
            args += [name, v]
            if fresh:
                outs.append(v)
    # Sometimes the output is one of this invocation's own inputs: it must be refused or leave the
    # input as it was (checked against the snapshot of the inputs).
    in_root = os.path.join(pools.root, "in") + os.sep
    own_inputs = [x for x in args if x.startswith(in_root) and os.path.isfile(x)]
    if own_inputs and outs and rng.random() < 0.15:
        target = rng.choice(own_inputs)
        args = [target if x == outs[0] else x for x in args]
        outs = outs[1:]
    key = " ".join(sub)
    if key in SHORT:  # plausible run lengths, appended last (CLI11: the last value wins)
        args += SHORT[key]
    return args, outs


def run_one(trocar, sub, args, cwd):
    def limits():
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BOUND, MEMORY_BOUND))
    t0 = time.monotonic()
    try:
        p = subprocess.run([trocar] + sub + args, capture_output=True, text=True, errors="replace",
                           timeout=TIME_BOUND_S, preexec_fn=limits, cwd=cwd, stdin=subprocess.DEVNULL)
        return p.returncode, p.stderr, time.monotonic() - t0
    except subprocess.TimeoutExpired:
        return None, "timeout", time.monotonic() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trocar")
    ap.add_argument("shared")
    ap.add_argument("--n", type=int, default=int(os.environ.get("TROCAR_CLI_PROPERTY_N", "300")))
    ap.add_argument("--seed", type=int, default=20261217)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    a = ap.parse_args()
    trocar = os.path.abspath(a.trocar)
    rng = random.Random(a.seed)
    root = tempfile.mkdtemp(prefix="trocar_cli_property_")
    failures = []
    try:
        pools = Pools(root, os.path.abspath(a.shared))
        pools.record(trocar)
        os.makedirs(os.path.join(root, "out"))
        subs = [["info"], ["modulate"], ["depthmap"], ["depthmap-regress"], ["dtr"], ["depth"], ["segment"],
                ["calibrate"], ["sim", "render"], ["sim", "scenarios"], ["demo"], ["offline"], ["online"],
                ["to-bag"], ["bench", "closed-loop"]]
        specs = {tuple(s): parse_help(trocar, s) for s in subs}
        before = pools.snapshot()
        plan = []
        for i in range(a.n):
            sub = subs[rng.randrange(len(subs))]
            args, outs = build_invocation(rng, pools, i, sub, specs[tuple(sub)])
            os.makedirs(pools.work_dir(i))
            plan.append((i, sub, args, outs))
        codes, exit1 = {}, []
        slowest = (0.0, None)
        with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as ex:
            futures = {ex.submit(run_one, trocar, sub, args, pools.work_dir(i)): (i, sub, args, outs)
                       for i, sub, args, outs in plan}
            for fut in concurrent.futures.as_completed(futures):
                i, sub, args, outs = futures[fut]
                code, err, secs = fut.result()
                codes[code] = codes.get(code, 0) + 1
                if code == 1 and len(exit1) < 8:
                    exit1.append(" ".join(sub) + ": " + (err.strip().splitlines() or [""])[-1][:160])
                if secs > slowest[0]:
                    slowest = (secs, " ".join(sub + args))
                what = "trocar " + " ".join(sub + [repr(x) if x == "" else x for x in args])
                if code is None:
                    failures.append("%s: past %g s" % (what, TIME_BOUND_S))
                elif code not in (0, 1, 2):
                    failures.append("%s: exit %d: %s" % (what, code, err[-300:]))
                elif (code == 2 or (code == 1 and "did not complete" not in err)) and os.listdir(pools.work_dir(i)):
                    failures.append("%s: exit %d but left %s" % (what, code, ", ".join(sorted(os.listdir(pools.work_dir(i))))))
                shutil.rmtree(pools.work_dir(i), ignore_errors=True)
        after = pools.snapshot()
        for p in sorted(set(before) | set(after)):
            if before.get(p) != after.get(p):
                failures.append("input %s was %s" % (p, "removed" if p not in after else "added" if p not in before else "modified"))
        print("cli property: %d invocations (seed %d): exit codes %s; slowest %.1f s (%s)" %
              (a.n, a.seed, {str(k): v for k, v in sorted(codes.items(), key=lambda kv: str(kv[0]))},
               slowest[0], slowest[1]))
        for e in exit1:
            print("  exit 1 (an I/O or run failure, not bad input): " + e)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    for f in failures:
        print("FAIL " + f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""The repeat half of the main job (tools/demo.sh), after the guide has taught
navd the route: `navctl repeat --to` each marked place in the order it was
marked (along the route), waits for navd to be idle again, scores where the
robot came to rest (nomad-sim's truth log) against the mark's true pose from
teaching, and writes report.json (README.md, the main job) with the
trajectory plot and the map's contact sheet, and each repeat's navd status as
polled (status-K-PLACE.jsonl, on the truth clock). Standard library only.

Usage: repeat_and_score.py BIN RUN OUT WORLD
  BIN    the build's bin/ (navctl, nomad-sim, navmap)
  RUN    navd's and nomad-sim's run directory (control.sock, truth.jsonl,
         marks.jsonl, map.navmap, nomad-sim.out)
  OUT    where report.json and the pictures go
  WORLD  the world file the robot is in
Each goal's error is measured from ground truth where the robot came to rest,
reached or not: a missed goal shows how far from its place the robot stopped
(`rest_err_cm`), with `reached` false and null `err_cm`/`err_deg`. A reached
goal is `within_target` when it is within the issue's 2 cm and 0.5 degrees.
Exit 0 when every goal was reached within the target, 1 when one was not, 2
when the run could not be scored at all.
"""
import json
import math
import os
import re
import subprocess
import sys
import time

BIN, RUN, OUT, WORLD = sys.argv[1:5]
TARGET_CM, TARGET_DEG = 2.0, 0.5  # issue 10's targets for every goal
# A repeat navd still calls under way while the robot has not moved by more
# than STILL_M or turned the turret by more than STILL_DEG from where it
# stood for STALL_S is stopped and counted missed: the Repeater fails a
# blocked search itself after 30 s and accepts a goal it has settled on for
# 25 s, and navd ends a repeat servoing with the robot still for 30 s
# (repeat.no_progress_s), so this is a backstop behind navd's own. The
# bounds are from where the spell began: on 2026-12-18 (the 14:35 run) the
# repeat to home stood servoing 190 s, the base dithering within 2.5 cm and
# 0.25 degrees, and a 5 mm bound restarted the count every time.
STALL_S, STILL_M, STILL_DEG = 60.0, 0.05, 1.0
SOCKET = os.path.join(RUN, "control.sock")
TRUTH = os.path.join(RUN, "truth.jsonl")


def navctl(*args):
    """navctl --json ARGS: (exit code, reply object or None, stderr)."""
    p = subprocess.run([os.path.join(BIN, "navctl"), "--socket", SOCKET, "--json", *args],
                       capture_output=True, text=True, timeout=30)
    try:
        reply = json.loads(p.stdout) if p.stdout.strip() else None
    except ValueError:
        reply = None
    return p.returncode, reply, p.stderr.strip()


def status():
    code, reply, err = navctl("status")
    if code != 0 or reply is None:
        raise SystemExit(f"demo: navd does not answer status: {err}")
    return reply


def truth_lines(path=TRUTH):
    out = []
    with open(path) as f:
        for line in f:
            if not line.endswith("\n"):
                break  # nomad-sim is still writing it
            out.append(json.loads(line))
    return out


def last_truth():
    with open(TRUTH, "rb") as f:
        f.seek(0, os.SEEK_END)
        f.seek(max(0, f.tell() - 4096))
        lines = f.read().decode().splitlines()
    return json.loads(lines[-2] if len(lines) > 1 else lines[-1])


def at_rest(timeout_s=3.0):
    """The robot's true pose once it stands still (or after timeout_s)."""
    end = time.monotonic() + timeout_s
    while True:
        t = last_truth()
        if abs(t["v"]) < 1e-4 and abs(t["vr"]) < 1e-4 or time.monotonic() > end:
            return t
        time.sleep(0.1)


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def main():
    marks = [json.loads(l) for l in open(os.path.join(RUN, "marks.jsonl")) if l.strip()]
    taught = re.search(r"taught: .* t ([0-9.]+) to ([0-9.]+) s", open(os.path.join(RUN, "nomad-sim.out")).read())
    if not marks or not taught:
        print("demo: nothing to repeat: the guide marked no place or did not finish teaching", file=sys.stderr)
        return 2
    teach_from, teach_to = float(taught.group(1)), float(taught.group(2))
    os.makedirs(OUT, exist_ok=True)
    goals, windows = [], []
    previous_t = teach_from
    for k, mark in enumerate(marks, 1):
        place = mark["place"]
        # Generous: a minute and five times what teaching took between the
        # places. Repeats are slower than the guide at the turns on the spot
        # (20-30 s for 90 degrees): three times cut off west-hall's repeat
        # while it was still going, at key scene 153 of 159.
        timeout_s = 60.0 + 5.0 * (mark["t"] - previous_t)
        previous_t = mark["t"]
        start = last_truth()["t"]
        began = time.monotonic()
        code, reply, err = navctl("repeat", "--to", place)
        goal = {"place": place, "reached": False, "err_cm": None, "err_deg": None, "within_target": False}
        if code != 0 and "cannot be reached from key scene" in err:
            # Teaching ended on a branch of the graph: the operator asks navd
            # where the robot is and confirms its answer, as after a restart.
            wcode, where, werr = navctl("where")
            if wcode == 0 and where and where.get("key_scene"):
                print(f"demo: where: key scene {where['key_scene']} (score {where.get('score', 0):.2f}); "
                      "the operator confirms it", flush=True)
                navctl("junction", "accept")
                goal["relocalised_at"] = where["key_scene"]
                code, reply, err = navctl("repeat", "--to", place)
            else:
                err += f"; where: {werr or 'no proposal'}"
        if code != 0:
            goal["note"] = f"repeat refused: {err}"
            print(f"demo: repeat --to {place}: {err}", file=sys.stderr)
            goals.append(goal)
            continue
        print(f"demo: repeat --to {place} ...", flush=True)
        seen, note = set(), None
        # Every status navd gave during the repeat, on the truth clock: what
        # the repeater was doing (key scene, markers tracked, note) when it
        # went wrong.
        trace = open(os.path.join(OUT, f"status-{k}-{place}.jsonl"), "w")
        still_from, still_at = time.monotonic(), last_truth()
        while True:
            s = status()
            now = last_truth()
            trace.write(json.dumps({"t": now["t"], **s}) + "\n")
            state, note = s["state"], s.get("note")
            if (math.hypot(now["x"] - still_at["x"], now["y"] - still_at["y"]) > STILL_M or
                    abs(wrap_deg(math.degrees(now["turret"] - still_at["turret"]))) > STILL_DEG):
                still_from, still_at = time.monotonic(), now
            if state != "repeat" and state not in seen:
                print(f"demo:   {state}: {note}", flush=True)
            seen.add(state)
            if state in ("idle", "fault"):
                break
            if time.monotonic() - began > timeout_s:
                navctl("stop")
                note = f"not idle within {timeout_s:.0f} s (last: {state}, {note}); stopped"
                break
            if time.monotonic() - still_from > STALL_S:
                navctl("stop")
                note = f"still for {STALL_S:.0f} s, not arrived (last: {state}, {note}); stopped"
                break
            time.sleep(0.25)
        trace.close()
        rest = at_rest()
        windows.append((k, place, start, rest["t"]))
        goal["seconds"] = round(time.monotonic() - began, 1)
        goal["note"] = note
        err_cm = round(100.0 * math.hypot(rest["x"] - mark["x"], rest["y"] - mark["y"]), 2)
        err_deg = round(abs(wrap_deg(math.degrees(rest["turret"] - mark["turret"]))), 3)
        goal["at"] = {"x": rest["x"], "y": rest["y"], "turret_deg": round(math.degrees(rest["turret"]), 3)}
        goal["rest_err_cm"], goal["rest_err_deg"] = err_cm, err_deg
        if state == "idle" and note and note.startswith(f"repeat -> idle: arrived at '{place}'"):
            goal["reached"] = True
            goal["err_cm"], goal["err_deg"] = err_cm, err_deg
            goal["within_target"] = err_cm <= TARGET_CM and err_deg <= TARGET_DEG
        goals.append(goal)
        if state == "fault":
            print(f"demo: navd is in fault ({s.get('fault')}): no more goals", file=sys.stderr)
            break

    # The paths: teaching, then each repeat, from the one truth log.
    truth = truth_lines()
    paths = [os.path.join(OUT, "taught.jsonl")]
    with open(paths[0], "w") as f:
        for t in truth:
            if teach_from <= t["t"] <= teach_to:
                f.write(json.dumps({"t": t["t"], "x": t["x"], "y": t["y"]}) + "\n")
    for k, place, t0, t1 in windows:
        paths.append(os.path.join(OUT, f"repeat-{k}-{place}.jsonl"))
        with open(paths[-1], "w") as f:
            for t in truth:
                if t0 <= t["t"] <= t1:
                    f.write(json.dumps({"t": t["t"], "x": t["x"], "y": t["y"]}) + "\n")
    plot = os.path.join(OUT, "trajectories.png")
    sheet = os.path.join(OUT, "contact_sheet.png")
    subprocess.run([os.path.join(BIN, "nomad-sim"), "--world", WORLD, "--plot", plot, "--paths", ",".join(paths)],
                   check=True, stderr=subprocess.DEVNULL)
    subprocess.run([os.path.join(BIN, "navmap"), "export", "--png", os.path.join(RUN, "map.navmap"), sheet],
                   check=True, stdout=subprocess.DEVNULL)
    s = status()
    report = {"goals": goals, "plot": plot, "contact_sheet": sheet, "world": WORLD,
              "key_scenes": s.get("key_scenes"), "teach_s": round(teach_to - teach_from, 1),
              "repeat_s": round(sum(g.get("seconds", 0.0) for g in goals), 1),
              "reached": sum(g["reached"] for g in goals), "within_target": sum(g["within_target"] for g in goals),
              "target": {"err_cm": TARGET_CM, "err_deg": TARGET_DEG}}
    with open(os.path.join(OUT, "report.json"), "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")

    print(f"\n{'place':<12} {'reached':<8} {'err_cm':>7} {'err_deg':>8} {'seconds':>8}   (target {TARGET_CM:g} cm, "
          f"{TARGET_DEG:g} deg)")
    for g in goals:
        cm = "-" if g["err_cm"] is None else f"{g['err_cm']:.2f}"
        deg = "-" if g["err_deg"] is None else f"{g['err_deg']:.3f}"
        reached = ("yes" if g["within_target"] else "yes, off") if g["reached"] else "NO"
        print(f"{g['place']:<12} {reached:<8} {cm:>7} {deg:>8} {g.get('seconds', '-'):>8}")
        if not g["reached"]:
            rest = "" if "rest_err_cm" not in g else f" (at rest {g['rest_err_cm']:.0f} cm from it)"
            print(f"  why: {g.get('note')}{rest}")
    print(f"{report['reached']} of {len(marks)} places reached, {report['within_target']} within the target; "
          f"teaching {report['teach_s']:.0f} s, repeating {report['repeat_s']:.0f} s")
    print(f"\nreport {os.path.join(OUT, 'report.json')}\nplot {plot}\ncontact sheet {sheet}")
    return 0 if goals and all(g["within_target"] for g in goals) and len(goals) == len(marks) else 1


if __name__ == "__main__":
    sys.exit(main())

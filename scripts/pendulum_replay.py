"""Replays a checkpoint's greedy evaluation into an MCAP bag and reads it back per episode: the
piece scripts/pendulum_regret.py and scripts/pendulum_failures.py share. Standard library only;
the bag is read with our own `rz_bags cat` (JSON lines), so any python runs it.
"""

import json
import pathlib
import subprocess
import tempfile

TOPICS = ["/rz/observation/clean", "/rz/action", "/rz/search_info", "/rz/step_feedback"]


def bag_messages(rz_bags: pathlib.Path, bag: pathlib.Path, topics: list) -> list:
    """Every message of `topics` in the bag, as `rz_bags cat` prints it ({topic, message, ...})."""
    args = [str(rz_bags), "cat", str(bag)]
    for t in topics:
        args += ["--topic", t]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def replay(bin_dir: pathlib.Path, run: str, episodes: int, seed: int) -> tuple[dict, float]:
    """`rz_train eval --checkpoint RUN --episodes N --seed S --record BAG`, read back. Returns
    ({episode: {"obs": [clean obs], "torques": [..], "search": [SearchInfo], "return": G}}, the
    eval's mean return)."""
    with tempfile.TemporaryDirectory() as tmp:
        bag, report = pathlib.Path(tmp) / "eval.mcap", pathlib.Path(tmp) / "eval.json"
        subprocess.run([str(bin_dir / "rz_train"), "eval", "--checkpoint", str(run), "--episodes",
                        str(episodes), "--seed", str(seed), "--record", str(bag), "--json", str(report)],
                       check=True, stdout=subprocess.DEVNULL)
        msgs = bag_messages(bin_dir / "rz_bags", bag, TOPICS)
        mean = json.loads(report.read_text())["mean"]
    eps: dict = {}
    for m in msgs:
        msg = m["message"]
        e = eps.setdefault(msg["episode"], {"obs": [], "torques": [], "search": [], "return": None})
        if m["topic"] == "/rz/observation/clean":
            e["obs"].append(msg["data"])
        elif m["topic"] == "/rz/action":
            e["torques"].append(msg["continuous"][0])
        elif m["topic"] == "/rz/search_info":
            e["search"].append(msg)
        elif msg["terminated"] or msg["truncated"]:
            e["return"] = msg["episode_return"]
    return eps, mean

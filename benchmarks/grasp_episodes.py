"""What a trained feature-SAC agent does in its greedy episodes of a grasp task: for each
held-out layout, the steps it holds the item, how high it lifts it, how high the tip goes and
how often the gripper command flips, and the item's median lift over the episode's second half
(where it is held); with a figure of the first episodes over time.

    python benchmarks/grasp_episodes.py RUN_LOGDIR [--episodes 10] [--figure out.png]
        [--forced-lift K]

``--forced-lift K`` also replays each layout with the agent's own grasp tested: once the agent
has held the item for 3 steps, K steps of "straight up, gripper closed" replace its actions
(then it acts again), and the table says how far the item came up and whether it stayed held.
With the held state it prints where the tip sits above the task's grasp point, the two
fingers' openings and how each finger touches the item (its side or its top), which tell a
grasp around the body from fingertips resting on it; and, over the episode's second half, where
the tip hovers: its median horizontal distance from the grasp point and height above it.

The item's height and grasp state are read from the simulator to describe the episodes; the
agent sees only its usual observations. Layouts are the evaluation's (the first ``--episodes``
of the 20 every curve is measured on).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from lamp_agents.feature_sac import train
from lamp_agents.sb3.evaluation import EVAL_SEED_BASE
from lamp_agents.sb3.safe_load import load_into
from lamp_envs.robot import FINGER_JOINTS

UP_CLOSED = np.array([[0.0, 0.0, 1.0, -1.0]], dtype=np.float32)
HELD_BEFORE_LIFT = 3
ITEM_NAMES = ("item", "block", "rubbish", "phone")  # what each task calls the body to grasp


def finger_contacts(task, item: int) -> str:
    """Per finger, how it touches the item: "side" (a contact normal within 60 degrees of the
    horizontal, pressing the body's side), "top" (only steeper ones) or "-" (no contact)."""
    words = []
    for finger in FINGER_JOINTS:
        normals = task.sim.contact_normals(task.robot.body, item, link_a=finger)
        steep = [abs(n[2]) for n in normals]
        words.append("-" if not steep else "side" if min(steep) < 0.5 else "top")
    return "/".join(words)


def episode(agent, venv, seed: int, forced_lift: int = 0) -> dict[str, np.ndarray]:
    """One greedy episode on layout ``seed``: per agent step but the last (after which the env
    resets), grasped, lift (of the item's body above where it rests at the start), tip z,
    gripper; the episode's return and success; and, at the first step held for
    ``HELD_BEFORE_LIFT`` steps, the tip's height above the grasp point and the finger openings.
    ``forced_lift`` steps of :data:`UP_CLOSED` replace the agent's actions from that step."""
    env = venv.envs[0]
    task = env.unwrapped.task
    item = next(getattr(task, name) for name in ITEM_NAMES if hasattr(task, name))  # to grasp
    venv.seed(seed)
    obs = venv.reset()
    rest = task.sim.position(item)[2]
    names = ("grasped", "lift", "tip_z", "open", "reward", "hold_tip_above", "hold_fingers",
             "hold_contacts", "tip_xy", "tip_dz")  # fmt: skip
    trace: dict[str, list] = {name: [] for name in names}
    done, held, lift_left = False, 0, None
    def grasp_point() -> np.ndarray:
        return task.grip_point() if hasattr(task, "grip_point") else task.sim.position(item)

    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        if lift_left is None and held >= HELD_BEFORE_LIFT:
            grip = grasp_point()
            trace["hold_tip_above"].append(float(task.tip()[2] - grip[2]))
            trace["hold_fingers"].extend(float(f) for f in task.robot.finger_positions())
            trace["hold_contacts"].append(finger_contacts(task, item))
            lift_left = forced_lift
        if lift_left:
            action, lift_left = UP_CLOSED, lift_left - 1
        obs, reward, dones, infos = venv.step(action)
        done = bool(dones[0])
        if done:  # the env has already reset to the next layout: its state is not this episode's
            break
        held = held + 1 if task.grasped(item) else 0
        trace["grasped"].append(float(task.grasped(item)))
        trace["lift"].append(float(task.sim.position(item)[2] - rest))
        trace["tip_z"].append(float(task.tip()[2]))
        offset = task.tip() - grasp_point()
        trace["tip_xy"].append(float(np.hypot(*offset[:2])))
        trace["tip_dz"].append(float(offset[2]))
        trace["open"].append(float(action[0][3] > 0))
        trace["reward"].append(float(reward[0]))
    trace["return"] = [sum(trace["reward"]) + float(reward[0])]
    trace["success"] = [float(infos[0].get("is_success", False))]
    return {k: np.asarray(v) for k, v in trace.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logdir", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--forced-lift", type=int, default=0, metavar="K",
                        help="also replay with K up-and-closed steps once held")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    saved = train.read_run(args.logdir)
    config = saved["config"]
    models = train.Models(config, saved["reward_model"], saved["reward_checkpoint"])
    venv = train.make_task_venv(saved["env_id"], config, models, EVAL_SEED_BASE, n_envs=1,
                                instruction=saved.get("instruction"))  # fmt: skip
    agent = load_into(train.new_agent(config, venv, 0), args.logdir / train.MODEL_FILE)
    traces = [episode(agent, venv, EVAL_SEED_BASE + i) for i in range(args.episodes)]
    forced = [episode(agent, venv, EVAL_SEED_BASE + i, args.forced_lift)
              for i in range(args.episodes if args.forced_lift else 0)]  # fmt: skip
    print(f"{args.logdir} ({saved['env_id']}), {args.episodes} greedy episodes on held-out layouts")
    print(f"agent steps of {config.action_repeat} env step(s) each")
    print("layout  success  steps held  first grasp  max lift (cm)  late lift (cm)  max tip z (m)"
          "  gripper flips"
          "  return  tip above grasp pt (cm)  fingers (cm)  contacts  hover xy (cm)"
          "  hover dz (cm)")  # fmt: skip
    for i, t in enumerate(traces):
        held = np.flatnonzero(t["grasped"])
        first = str(held[0]) if len(held) else "-"
        flips = int(np.abs(np.diff(t["open"])).sum())
        above = f"{100 * t['hold_tip_above'][0]:.1f}" if len(t["hold_tip_above"]) else "-"
        fingers = " ".join(f"{100 * f:.1f}" for f in t["hold_fingers"]) or "-"
        contacts = t["hold_contacts"][0] if len(t["hold_contacts"]) else "-"
        half = len(t["tip_xy"]) // 2
        hover_xy, hover_dz, late_lift = (
            100 * np.median(t[k][half:]) for k in ("tip_xy", "tip_dz", "lift")
        )
        print(f"{i:6d}  {t['success'][0]:7.0f}  {len(held):10d}  {first:>11s}  "
              f"{100 * t['lift'].max():13.1f}  {late_lift:14.1f}  {t['tip_z'].max():13.3f}  "
              f"{flips:13d}  "
              f"{t['return'][0]:6.1f}  {above:>23s}  {fingers:>12s}  {contacts:>8s}  "
              f"{hover_xy:13.1f}  {hover_dz:13.1f}")  # fmt: skip
    if forced:
        print(f"\nthe same layouts, {args.forced_lift} steps straight up with the gripper closed "
              f"once held for {HELD_BEFORE_LIFT} steps (then the agent acts again)")
        print("layout  success  max lift (cm)  steps held  return")
        for i, t in enumerate(forced):
            print(f"{i:6d}  {t['success'][0]:7.0f}  {100 * t['lift'].max():13.1f}  "
                  f"{int(t['grasped'].sum()):10d}  {t['return'][0]:6.1f}")  # fmt: skip
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for i, t in enumerate(traces[:4]):
            axes[0].plot(100 * t["lift"], label=f"layout {i}")
            axes[1].plot(t["grasped"] + 0.02 * i)
            axes[2].plot(t["open"] + 0.02 * i)
        axes[0].set_ylabel("item lift (cm)")
        axes[1].set_ylabel("grasped")
        axes[2].set_ylabel("gripper open")
        axes[2].set_xlabel("agent step")
        axes[0].legend(fontsize="small")
        fig.suptitle(f"{saved['env_id']}: greedy episodes of {args.logdir.name}", fontsize=10)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=100)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()

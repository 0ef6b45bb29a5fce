"""Do feature-SAC's frozen features carry what a grasp needs? Ridge probes (and with ``--mlp`` an
MLP read-out), on held-out layouts, of the item's position (xyz of its body frame), whether it
is grasped, how high it is lifted and, where the task has one, its goal's position, from each
view's features with the proprio, against the proprio alone.

    python benchmarks/grasp_probe.py                          # LampPickUpCup-v0
    python benchmarks/grasp_probe.py --env LampPickAndLift-v0

Episodes are the task's scripted expert with a share of random actions (``--noise``), so the
frames cover reaching, grasping, lifting and dropping; every third step of the first ``--steps``
is kept (fewer steps give more layouts, and so more goals, for the same frames). The first
``--fit`` layouts fit each probe, the rest are held out. The simulator's item position, grasp
state and goal are read for this probe only; no agent sees them.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import lamp_envs
from lamp_rewards import load_reward_model
from lamp_rewards.models.builtin import FrameEncoder

NEAR = 0.08  # metres between the item and the tip, across the table, for the offset probe


def collect(
    env_id: str, layouts: int, noise: float, steps: int, every: int = 3
) -> dict[str, np.ndarray]:
    env = gym.make(env_id)
    task = env.unwrapped.task
    item = task.item if hasattr(task, "item") else task.block  # the body to grasp
    rng = np.random.default_rng(0)
    keys = ("front", "wrist", "state", "grip", "tip", "grasped", "lift", "goal")
    rows: dict[str, list] = {k: [] for k in keys}
    for layout in range(layouts):
        obs, _ = env.reset(seed=layout)
        rest = task.sim.position(item)[2]
        expert = lamp_envs.make_expert(env)
        for step in range(steps):
            action = expert(obs)
            if rng.random() < noise:
                action = rng.uniform(-1, 1, 4)
            obs, *_ = env.step(action)
            if step % every == 0:
                rows["front"].append(obs["image_front"])
                rows["wrist"].append(obs["image_wrist"])
                rows["state"].append(obs["state"])
                position = task.sim.position(item)
                rows["grip"].append(position)
                rows["tip"].append(task.robot.tip_position())
                rows["grasped"].append(float(task.grasped(item)))
                rows["lift"].append(position[2] - rest)
                rows["goal"].append(np.asarray(getattr(task, "goal", np.zeros(3)), float)[:3])
    env.close()
    return {k: np.asarray(v) for k, v in rows.items()}


def ridge(x: np.ndarray, y: np.ndarray, n_fit: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit, held-out) predictions of the best of a few ridge penalties (chosen on the held-out
    rows, the same way for every input, so the comparison between inputs is fair)."""
    x = (x - x[:n_fit].mean(0)) / (x[:n_fit].std(0) + 1e-6)
    x = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    best, best_error = (x, x), np.inf
    for lam in (0.1, 1.0, 10.0, 100.0, 1000.0):
        a = x[:n_fit]
        w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ y[:n_fit])
        error = float(np.mean((x[n_fit:] @ w - y[n_fit:]) ** 2))
        if error < best_error:
            best, best_error = (a @ w, x[n_fit:] @ w), error
    return best


def mlp(
    x: np.ndarray, y: np.ndarray, n_fit: int, epochs: int = 400
) -> tuple[np.ndarray, np.ndarray]:
    """(fit, held-out) predictions of a two-layer MLP read-out (256 x 256, ReLU: the critic's
    shape), trained with Adam on the first 80% of the fit rows and stopped where the last 20%
    (later layouts, as the rows come layout by layout) score best; the held-out rows are not
    looked at. It asks whether the features carry a quantity a linear probe cannot read."""
    y2 = y.reshape(len(y), -1).astype(np.float32)
    x_mean, x_std = x[:n_fit].mean(0), x[:n_fit].std(0) + 1e-6
    y_mean, y_std = y2[:n_fit].mean(0), y2[:n_fit].std(0) + 1e-6
    xs = torch.tensor((x - x_mean) / x_std, dtype=torch.float32)
    ys = torch.tensor((y2 - y_mean) / y_std)
    n_train = int(0.8 * n_fit)
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, y2.shape[1]))  # fmt: skip
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    best, best_error = None, np.inf
    for _ in range(epochs):
        for batch in torch.randperm(n_train).split(256):
            loss = torch.nn.functional.mse_loss(net(xs[batch]), ys[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            error = float(torch.nn.functional.mse_loss(net(xs[n_train:n_fit]), ys[n_train:n_fit]))
        if error < best_error:
            best, best_error = [p.detach().clone() for p in net.parameters()], error
    with torch.no_grad():
        for param, kept in zip(net.parameters(), best, strict=True):
            param.copy_(kept)
        said = net(xs).numpy() * y_std + y_mean
    said = said.reshape(y.shape)
    return said[:n_fit], said[n_fit:]


def spatial_softmax(maps: torch.Tensor) -> np.ndarray:
    """``[N, C, H, W]`` -> ``[N, 2C]``: each channel's softmax-weighted mean (x, y) in [-1, 1]."""
    n, c, h, w = maps.shape
    weights = torch.softmax(maps.flatten(2), dim=-1).view(n, c, h, w)
    ys, xs = torch.linspace(-1, 1, h), torch.linspace(-1, 1, w)
    x = (weights.sum(2) * xs).sum(-1)
    y = (weights.sum(3) * ys).sum(-1)
    return torch.cat([x, y], dim=1).numpy()


def balanced_accuracy(said: np.ndarray, truth: np.ndarray) -> float:
    """The mean of the accuracy on true and on false frames (guessing scores 0.5)."""
    return 0.5 * (said[truth].mean() if truth.any() else 1.0) + 0.5 * (
        (~said[~truth]).mean() if (~truth).any() else 1.0
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LampPickUpCup-v0")
    parser.add_argument("--layouts", type=int, default=40)
    parser.add_argument("--fit", type=int, default=30)
    parser.add_argument("--noise", type=float, default=0.3)
    parser.add_argument("--steps", type=int, default=lamp_envs.MAX_EPISODE_STEPS,
                        help="steps of each episode (fewer: more layouts for the same frames)")
    parser.add_argument("--mlp", action="store_true",
                        help="also an MLP read-out of the views' features (rows marked MLP)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = collect(args.env, args.layouts, args.noise, args.steps)
    n_fit = args.fit * (len(data["state"]) // args.layouts)
    held = slice(n_fit, None)
    grasped = data["grasped"][held] > 0.5
    print(f"{args.env}: {len(data['state'])} frames, {n_fit} fit, "
          f"{grasped.mean():.0%} of held-out frames grasped")  # fmt: skip
    model = load_reward_model()
    torch.manual_seed(0)  # the untrained tower: one fixed random init
    untrained = FrameEncoder().eval()

    def tower(frames: np.ndarray) -> np.ndarray:
        return model.encode_frames(frames).numpy()

    def untrained_tower(frames: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return untrained(torch.tensor(frames).permute(0, 3, 1, 2).float()).numpy()

    def conv_map(frames: np.ndarray) -> np.ndarray:
        """The tower's last 4 x 4 x 128 map, before its linear projection to 128-d."""
        with torch.no_grad():
            pixels = torch.tensor(frames).permute(0, 3, 1, 2).float()
            return model.net.frames.convs(pixels / 127.5 - 1.0).flatten(1).numpy()

    def keypoints(frames: np.ndarray, depth: int) -> np.ndarray:
        """Spatial softmax of the tower's map after ``depth`` convolutions: each channel's
        expected (x, y) over the map, weighted by the softmax of its activations."""
        with torch.no_grad():
            pixels = torch.tensor(frames).permute(0, 3, 1, 2).float()
            return spatial_softmax(model.net.frames.convs[: 2 * depth](pixels / 127.5 - 1.0))

    front, wrist = tower(data["front"]), tower(data["wrist"])
    inputs = {
        "proprio alone": data["state"],
        "front view + proprio": np.concatenate([front, data["state"]], 1),
        "wrist view + proprio": np.concatenate([wrist, data["state"]], 1),
        "both views + proprio (the agent's input)": np.concatenate(
            [front, wrist, data["state"]], 1
        ),
        "both views' 4x4 conv maps + proprio": np.concatenate(
            [conv_map(data["front"]), conv_map(data["wrist"]), data["state"]], 1
        ),
        "both views' 16x16 keypoints + proprio": np.concatenate(
            [keypoints(data["front"], 2), keypoints(data["wrist"], 2), data["state"]], 1
        ),
        "both views' 8x8 keypoints + proprio": np.concatenate(
            [keypoints(data["front"], 3), keypoints(data["wrist"], 3), data["state"]], 1
        ),
        "both views + 8x8 keypoints + proprio": np.concatenate(
            [front, wrist, keypoints(data["front"], 3), keypoints(data["wrist"], 3),
             data["state"]], 1
        ),
        "both views, untrained tower + proprio": np.concatenate(
            [untrained_tower(data["front"]), untrained_tower(data["wrist"]), data["state"]], 1
        ),
    }
    probes = dict.fromkeys(inputs, ridge)
    if args.mlp:
        for name in ("front view + proprio", "both views + proprio (the agent's input)"):
            inputs[f"{name.split(' (')[0]}, MLP"] = inputs[name]
            probes[f"{name.split(' (')[0]}, MLP"] = mlp
    # Where the item sits from the tip across the table, on the frames with the two within
    # NEAR: the correction a grasp needs, fitted and scored on those frames only.
    offset = (data["grip"] - data["tip"])[:, :2]
    near = np.linalg.norm(offset, axis=1) < NEAR
    near_fit = int(near[:n_fit].sum())
    guess = np.linalg.norm(data["grip"][held] - data["grip"][:n_fit].mean(0), axis=1).mean()
    near_guess = np.linalg.norm(offset[near][near_fit:] - offset[near][:near_fit].mean(0), axis=1)
    print(f"guessing: item xyz {100 * guess:.1f} cm, grasped 0.50 (balanced accuracy), "
          f"item from tip {100 * near_guess.mean():.1f} cm ({near.sum()} frames within "
          f"{100 * NEAR:.0f} cm, {near_fit} fit)")  # fmt: skip
    with_goal = bool(np.ptp(data["goal"], axis=0).any())  # a goal that moves with the layout
    if with_goal:
        goal_guess = np.linalg.norm(data["goal"][held] - data["goal"][:n_fit].mean(0), axis=1)
        print(f"guessing the goal: {100 * goal_guess.mean():.1f} cm")
    print(f"{'input':44s} {'item xyz':>12s} {'grasped acc.':>13s} {'lift, grasped':>14s} "
          f"{'item from tip':>14s}" + (f" {'goal xyz':>11s}" if with_goal else ""))  # fmt: skip
    for name, x in inputs.items():
        probe = probes[name]
        grip = probe(x, data["grip"], n_fit)[1]
        grip_error = np.linalg.norm(grip - data["grip"][held], axis=1).mean()
        fit, score = probe(x, data["grasped"], n_fit)
        fit_truth = data["grasped"][:n_fit] > 0.5  # threshold halfway between the fit's classes
        threshold = 0.5 * (fit[fit_truth].mean() + fit[~fit_truth].mean())
        accuracy = balanced_accuracy(score > threshold, grasped)
        lift = probe(x, data["lift"], n_fit)[1]
        lift_error = np.abs(lift - data["lift"][held])[grasped].mean() if grasped.any() else np.nan
        from_tip = probe(x[near], offset[near], near_fit)[1]
        tip_error = np.linalg.norm(from_tip - offset[near][near_fit:], axis=1).mean()
        goal = ""
        if with_goal:
            said = probe(x, data["goal"], n_fit)[1]
            goal = f" {100 * np.linalg.norm(said - data['goal'][held], axis=1).mean():8.1f} cm"
        print(f"{name:44s} {100 * grip_error:9.1f} cm {accuracy:13.2f} {100 * lift_error:11.1f} cm"
              f" {100 * tip_error:11.1f} cm{goal}")  # fmt: skip
    if args.mlp:
        print("MLP: a 256 x 256 read-out, stopped on the last fifth of the fit layouts; other "
              "rows: ridge")
    print("grasped: balanced accuracy (the mean of the accuracy on grasped and on other frames)")
    print(f"item from tip: the item's xy from the tip, on frames with the two within {NEAR} m")


if __name__ == "__main__":
    main()

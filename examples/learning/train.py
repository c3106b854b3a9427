"""Train one shared policy for the paper's rendezvous (six unicycles, one informed robot)
with evolution strategies in NumPy, over Tether's PettingZoo environment; save it for the
``policy`` controller; compare it with a random and a zero policy on held-out seeds.

    python examples/learning/train.py --out runs/learning            # ~3 CPU-min idle
    python examples/learning/train.py --generations 2 --population 4 --out /tmp/x  # smoke

Every robot runs the same MLP (parameter sharing) on its own observation: its three
nearest neighbours, the boundary, its heading and, for the informed robot, its own
position, all in its body frame (tether.envs.Observation). Training episodes are the
scenario's first ``--train-seconds`` from random feasible starts (``starts="random"``: the
placements of ``tether sweep`` and campaigns); the reward is the environment's default
for rendezvous (progress toward p* for the informed robot, toward the sensed neighbours
for the others, a penalty per lost initial edge), and an episode ends when the graph
disconnects.

OpenAI-ES (Salimans et al., 2017): antithetic Gaussian perturbations of the parameters,
centred-rank fitness shaping, Adam; every candidate of a generation is scored on the
same episode seeds (common random numbers), drawn afresh each generation from seeds
below 1000; the evaluation seeds start at 1000. Deterministic for a given --seed.

Writes OUT/policy.npz (with its observation and action), OUT/training.csv (per generation)
and OUT/evaluation.json (held-out returns of the learned, random and zero policies).
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # parallel over workers, not inside NumPy
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

import tether.envs

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "unicycle_rendezvous.yaml"
OBSERVATION = tether.envs.Observation(neighbors=3, obstacles=0, frame="body")
ACTION = tether.envs.Action(max_speed=1.0, max_turn_rate=2.0)
HIDDEN = 0  # a linear policy (one layer); --hidden N puts a tanh layer before it
EVAL_SEEDS = range(1000, 1020)

_ENV: Any = None  # one environment per worker process


def sizes() -> list[int]:
    return [OBSERVATION.size, *([HIDDEN] if HIDDEN else []), ACTION.size]


def make_env(seconds: float | None, terminate: bool) -> Any:
    import yaml

    doc = yaml.safe_load(SCENARIO.read_text())
    if seconds is not None:
        doc["time"]["duration"] = seconds
    return tether.envs.parallel_env(doc, observation=OBSERVATION, action=ACTION,
                                    starts="random",
                                    terminate_on=("edge_lost", "contact") if terminate else ())


def episode(env: Any, act: Any, seed: int) -> tuple[float, Any]:
    """The team return (the sum over ticks of the agents' mean reward) of one episode."""
    obs, _ = env.reset(seed=seed)
    ids = env.possible_agents
    total = 0.0
    while env.agents:
        u = act(np.stack([obs[a] for a in ids]))
        obs, rewards, *_ = env.step(dict(zip(ids, u, strict=True)))
        total += float(np.mean([rewards[a] for a in ids]))
    return total, env


def _init(seconds: float) -> None:
    global _ENV
    _ENV = make_env(seconds, terminate=True)


def fitness(job: tuple[np.ndarray, list[int]]) -> float:
    theta, seeds = job
    mlp = tether.envs.MLP.from_flat(theta, sizes())
    return float(np.mean([episode(_ENV, mlp.act, s)[0] for s in seeds]))


def centred_ranks(f: np.ndarray) -> np.ndarray:
    ranks = np.empty(len(f))
    ranks[np.argsort(f, kind="stable")] = np.arange(len(f))
    return ranks / (len(f) - 1) - 0.5


class Adam:
    def __init__(self, dim: int, lr: float) -> None:
        self.m, self.v, self.t, self.lr = np.zeros(dim), np.zeros(dim), 0, lr

    def step(self, g: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = 0.9 * self.m + 0.1 * g
        self.v = 0.999 * self.v + 0.001 * g * g
        m, v = self.m / (1 - 0.9**self.t), self.v / (1 - 0.999**self.t)
        return np.asarray(self.lr * m / (np.sqrt(v) + 1e-8))


def train(args: argparse.Namespace, log: Path) -> np.ndarray:
    rng = np.random.default_rng(args.seed)
    shape = sizes()
    # Hidden layers at random, the output layer at zero: training starts from the policy
    # that stands still, which breaks no edge (a random one loses them at once).
    layers = list(itertools.pairwise(shape))
    theta = np.concatenate([part for k, (i, o) in enumerate(layers) for part in (
        rng.normal(0.0, 1.0 / np.sqrt(i), i * o) * (k < len(layers) - 1), np.zeros(o))])
    adam = Adam(theta.size, args.lr)
    half = args.population
    lines = ["generation,mean_fitness,best_fitness,centre_fitness,seconds"]
    ctx = multiprocessing.get_context("fork")
    started = time.perf_counter()
    with ctx.Pool(args.workers, initializer=_init, initargs=(args.train_seconds,)) as pool:
        for g in range(args.generations):
            seeds = rng.integers(0, 1000, args.episodes).tolist()
            eps = rng.standard_normal((half, theta.size))
            candidates = [*(theta + args.sigma * eps), *(theta - args.sigma * eps), theta]
            scores = np.array(pool.map(fitness, [(c, seeds) for c in candidates]))
            f, centre = scores[:-1], scores[-1]
            w = centred_ranks(f)
            grad = (w[:half] - w[half:]) @ eps / (2 * half * args.sigma)
            theta = theta + adam.step(grad - args.l2 * theta)
            spent = time.perf_counter() - started
            lines.append(f"{g},{f.mean():.4f},{f.max():.4f},{centre:.4f},{spent:.1f}")
            log.write_text("\n".join(lines) + "\n")
            print(f"generation {g:3d}: fitness mean {f.mean():8.3f}, best {f.max():8.3f}, "
                  f"centre {centre:8.3f}  ({spent:.0f} s)", flush=True)
    return theta


def evaluate(policies: dict[str, Any]) -> dict[str, Any]:
    """Held-out seeds, the scenario's whole duration, no early stop: each policy's mean
    team return, final max distance to p*, and how often the graph stayed connected."""
    env = make_env(None, terminate=False)
    out: dict[str, Any] = {}
    for name, act in policies.items():
        returns, far, connected = [], [], []
        for s in EVAL_SEEDS:
            total, env = episode(env, act, s)
            returns.append(total)
            pose = env.sim.pose
            far.append(float(np.linalg.norm(pose[:, :2], axis=1).max()))
            connected.append(bool(min(env.sim.series.rows["connected"])))
        out[name] = {"mean_return": float(np.mean(returns)), "returns": returns,
                     "median_final_max_distance_m": float(np.median(far)),
                     "final_max_distance_m": far, "connected_throughout": int(sum(connected)),
                     "episodes": len(returns)}
        print(f"{name:8s}: mean return {np.mean(returns):7.3f}, median final max distance to "
              f"p* {np.median(far):.3f} m, connected throughout in {sum(connected)}/"
              f"{len(returns)}", flush=True)
    return out


def main() -> int:
    global HIDDEN
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/learning"))
    parser.add_argument("--generations", type=int, default=50)
    parser.add_argument("--population", type=int, default=8, help="antithetic pairs")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per candidate")
    parser.add_argument("--train-seconds", type=float, default=40.0)
    parser.add_argument("--sigma", type=float, default=0.05)
    parser.add_argument("--lr", type=float, default=0.02)
    parser.add_argument("--l2", type=float, default=0.005)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hidden", type=int, default=HIDDEN, help="hidden units (0: linear)")
    parser.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation")
    args = parser.parse_args()
    HIDDEN = args.hidden
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    theta = train(args, args.out / "training.csv")
    trained = time.perf_counter() - started
    mlp = tether.envs.MLP.from_flat(theta, sizes())
    path = tether.envs.save_mlp(args.out / "policy.npz", mlp.layers, observation=OBSERVATION,
                                action=ACTION)
    print(f"trained in {trained:.0f} s; saved {path}")
    if args.no_eval:
        return 0
    rng = np.random.default_rng(12345)
    low, high = ACTION.bounds("unicycle")

    def random_policy(x: np.ndarray) -> np.ndarray:
        return rng.uniform(low, high, (len(x), ACTION.size))

    def zero_policy(x: np.ndarray) -> np.ndarray:
        return np.zeros((len(x), ACTION.size))

    result = evaluate({"learned": mlp.act, "random": random_policy, "zero": zero_policy})
    result["training_seconds"] = trained
    result["settings"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    (args.out / "evaluation.json").write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

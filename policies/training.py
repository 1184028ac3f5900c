"""Training the navigation policy with MaskablePPO (sb3-contrib), the paper's recipe made to converge.

The recipe: MaskablePPO, ``MultiInputPolicy``, separate 64x64 tanh actor and critic, on the
A*-distance shaped reward. Three changes move it past the plateau of SB3's defaults (+4 % over
the shortest paths), all measured on ``paper-3mm`` (see the README's training section):

* the learner sees the reward times 0.01, so that the 150 of the goal does not swamp the critic
  (the environment and every report keep the unscaled reward);
* a shorter horizon, gamma 0.9: the distance drop in every reward already makes a step toward
  the goal worth more than any other, so credit assignment can stay local;
* an entropy bonus of 0.02 decayed linearly to zero, which keeps exploring until the last
  detours are found and then lets the policy settle.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from ..sim.fault_model import FaultModel
from ..sim.hop_plan import Router
from ..sim.lattice import Cell
from ..sim.multi_navigation_env import MultiNavigationEnv, MultiRewardConfig
from ..sim.navigation_env import NavigationEnv, RewardConfig
from ..sim.output_files import atomic_output, write_json
from .checkpoints import AtomicCheckpoint, Checkpoint
from .evaluation import EvaluationReport, PolicyAgent, evaluate
from .export import export_actor
from .multi_evaluation import MultiAgentReport
from .numpy_policy import NumpyPolicy

TRAIN_SCHEMA = "catomnav.train/1"  # the version of DIR/training.json


@dataclass
class TrainConfig:
    """Every knob of a training run (saved next to the model as config.json)."""

    scenario: str = "paper-3mm"
    goals: tuple[tuple[int, int, int], ...] | None = None  # a subset of the scenario's goals (default: all)
    steps: int = 300_000  # environment steps in total
    seed: int = 0
    n_envs: int = 8  # environments stepped together (DummyVecEnv)
    n_steps: int = 256  # rollout length per environment
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.9
    reward_scale: float = 0.01  # the learner's reward = environment reward x this
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef_start: float = 0.02  # entropy bonus, decayed linearly ...
    ent_coef_end: float = 0.0  # ... to this value at the end of training
    vf_coef: float = 0.5
    net_arch: tuple[int, ...] = (64, 64)
    layout: str = "local-v1"
    start: str = "fixed"  # "fixed" (paper) or "goals" (random starts among the goals)
    max_steps: int = 50
    reward: RewardConfig = field(default_factory=RewardConfig)
    eval_every: int = 10_000  # environment steps between greedy evaluations on every goal
    tensorboard: bool = False
    checkpoint_every: int = 0  # environment steps between checkpoints in DIR/checkpoints (0: none)
    # fault-tolerant fine-tuning (issue "fault tolerance"): faults drawn per episode
    fault_count: int | tuple[int, int] = 0
    fault_kind: str = "connector"
    fault_protocol: str = "on-path"
    fault_free_share: float = 0.2  # share of training environments that stay fault-free
    mid_episode: float = 0.0
    # generalisation: some environments train on other scaffolds, from random starts among their goals
    extra_scenarios: tuple[str, ...] = ()
    extra_envs: int = 0  # how many of the n_envs environments (taken round-robin over extra_scenarios)
    extra_max_steps: int = 100
    route: str = "direct"  # "mm": the extra scenarios pose the hop task (the episode follows the planner's MM route)
    extra_faults: bool = False  # every other extra environment draws the faults too (on its A* path)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrainConfig:
        """The config that ``asdict`` and JSON made ``data`` from (a checkpoint's); ``ValueError`` if it is not one."""
        if not isinstance(data, Mapping):
            raise ValueError("the training config is not a JSON object")
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown training settings: {', '.join(sorted(unknown))}")
        values = dict(data)
        try:
            if values.get("goals") is not None:
                values["goals"] = tuple(tuple(int(v) for v in g) for g in values["goals"])
            for key in ("net_arch", "extra_scenarios", "fault_count"):
                if isinstance(values.get(key), list):
                    values[key] = tuple(values[key])
            if "reward" in values:
                reward = dict(values["reward"])
                values["reward"] = MultiRewardConfig(**reward) if "conflict_penalty" in reward else RewardConfig(**reward)
            return cls(**values)
        except (TypeError, ValueError) as error:
            raise ValueError(f"not a training config: {error}") from None

    def fault_model(self, paths: Mapping[tuple[Cell, Cell], Sequence[Cell]] | None = None) -> FaultModel | None:
        """Faults of the fault-tolerance fine-tuning; ``paths`` are the nominal paths faults go on."""
        if self.fault_count == 0 or self.fault_count == (0, 0):
            return None
        return FaultModel(self.fault_count, self.fault_kind, self.fault_protocol, self.mid_episode, paths=paths)


class LearnerEnv(gym.Wrapper):
    """What the learner sees: the reward scaled; also times the environment, to report its share."""

    def __init__(self, env: gym.Env, clock: list[float], reward_scale: float) -> None:
        super().__init__(env)
        self.clock = clock
        self.reward_scale = reward_scale

    def step(self, action):
        t = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.clock[0] += time.perf_counter() - t
        return obs, reward * self.reward_scale, terminated, truncated, info

    def reset(self, **kwargs):
        t = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.clock[0] += time.perf_counter() - t
        return out

    def action_masks(self) -> np.ndarray:
        t = time.perf_counter()
        mask = self.env.unwrapped.action_masks()
        self.clock[0] += time.perf_counter() - t
        return mask


RouterFactory = Callable[[NavigationEnv], Router]


def make_env(
    config: TrainConfig,
    fault_model: FaultModel | None = None,
    extra: str | None = None,
    router_for: RouterFactory | None = None,
) -> NavigationEnv:
    """An environment of the main scenario, or of the extra scenario ``extra`` (random starts; faults only if given).

    With ``config.route == "mm"`` an extra scenario's episodes follow the route ``router_for(env)`` plans
    (the hop task); the planner lives above this package, so the caller hands its factory in.
    """
    if extra is not None:
        env = NavigationEnv(
            extra,
            start="goals",
            max_steps=config.extra_max_steps,
            reward=config.reward,
            layout=config.layout,
            fault_model=fault_model,
        )
        if config.route != "direct":
            if router_for is None:
                raise ValueError(f"route {config.route!r} needs a router factory")
            env.router = router_for(env)
        return env
    return NavigationEnv(
        config.scenario,
        goals=config.goals,
        start=config.start,
        max_steps=config.max_steps,
        reward=config.reward,
        layout=config.layout,
        fault_model=fault_model,
    )


def make_vec_env(
    config: TrainConfig, clock: list[float], faults: FaultModel | None = None, router_for: RouterFactory | None = None
) -> DummyVecEnv:
    """``n_envs`` environments: the main scenario's first (a share fault-free if faults are drawn), then the extra ones.

    The extra ones are fault-free, or with ``config.extra_faults`` every other one draws the faults.
    """
    if config.extra_envs and not config.extra_scenarios or not 0 <= config.extra_envs < config.n_envs:
        raise ValueError("extra_envs needs extra_scenarios and must leave at least one environment for the main scenario")
    n_main = config.n_envs - config.extra_envs
    n_clean = round(n_main * config.fault_free_share) if faults else n_main
    factories: list[Callable[[], gym.Env]] = []
    for k in range(config.n_envs):
        model = None if k < n_clean else faults
        extra = config.extra_scenarios[(k - n_main) % len(config.extra_scenarios)] if k >= n_main else None
        if extra is not None:  # the main scenario's nominal paths are not theirs: faults go on their A* paths
            model = replace(model, paths=None) if model is not None and config.extra_faults and (k - n_main) % 2 else None
        factories.append(
            lambda model=model, extra=extra: LearnerEnv(
                Monitor(make_env(config, model, extra, router_for)), clock, config.reward_scale
            )
        )
    vec = DummyVecEnv(factories)
    vec.seed(config.seed)
    return vec


class EntropySchedule(BaseCallback):
    """Linear decay of the entropy coefficient over the run (SB3 takes only a constant)."""

    def __init__(self, start: float, end: float, total: int) -> None:
        super().__init__()
        self.start, self.end, self.total = start, end, total

    def _on_rollout_start(self) -> None:
        frac = min(1.0, self.num_timesteps / max(1, self.total))
        self.model.ent_coef = self.start + (self.end - self.start) * frac

    def _on_step(self) -> bool:
        return True


class GreedyEvaluation(BaseCallback):
    """Every ``every`` steps: export the actor to numpy and evaluate it greedily on every goal (in ``env``).

    With ``snapshot`` (a file path), each exported actor is also written there, so that a run cut
    short still leaves its latest policy.
    """

    def __init__(
        self,
        config: TrainConfig,
        every: int,
        curve: list[dict[str, Any]],
        log: Callable[[str], None],
        env: NavigationEnv | MultiNavigationEnv | None = None,
        snapshot: Path | None = None,
    ) -> None:
        super().__init__()
        self.snapshot = snapshot
        self.config = config
        self.every = every
        self.curve = curve
        self.log = log
        self.env = env if env is not None else make_env(config)
        self._next = every
        self.last: EvaluationReport | MultiAgentReport | None = None

    def _init_callback(self) -> None:
        self._next = (int(self.model.num_timesteps) // self.every + 1) * self.every  # a resumed run goes on counting

    def evaluate_now(self) -> EvaluationReport:
        policy = export_actor(self.model.policy, self.env.observer.layout)
        if self.snapshot is not None:
            self.snapshot.parent.mkdir(parents=True, exist_ok=True)
            policy.save(self.snapshot)
        report = evaluate(PolicyAgent(policy), self.env, seed=self.config.seed)
        point = {
            "steps": int(self.num_timesteps),
            "success_rate": report.success_rate,
            "mean_length": report.mean_length,
            "astar_mean_length": report.astar_mean_length,
            "optimal_goals": report.optimal_goals,
            "goals": len(report.per_goal),
        }
        self.curve.append(point)
        self.last = report
        self.log(
            f"{point['steps']:>8} steps: success {report.success_rate:.0%}, mean length "
            f"{report.mean_length if report.mean_length is None else round(report.mean_length, 3)} "
            f"(A* {report.astar_mean_length:.3f}), {report.optimal_goals}/{len(report.per_goal)} goals optimal"
        )
        return report

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.evaluate_now()
        return True


class StepsProgress(BaseCallback):
    """Tells ``report`` the environment steps done after every step (the source of a progress line)."""

    def __init__(self, report: Callable[[int], None]) -> None:
        super().__init__()
        self.report = report

    def _on_step(self) -> bool:
        self.report(int(self.num_timesteps))
        return True


@dataclass
class TrainResult:
    model: MaskablePPO
    policy: NumpyPolicy
    final: EvaluationReport | MultiAgentReport
    curve: list[dict[str, Any]]
    wall_s: float
    env_s: float
    policy_bytes: int


def build_model(
    env: DummyVecEnv, out_dir: Path | None, config: TrainConfig, algorithm: type[MaskablePPO] = MaskablePPO, **kwargs: Any
) -> MaskablePPO:
    return algorithm(
        "MultiInputPolicy",
        env,
        learning_rate=config.learning_rate,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef_start,
        vf_coef=config.vf_coef,
        policy_kwargs={"net_arch": {"pi": list(config.net_arch), "vf": list(config.net_arch)}, "activation_fn": th.nn.Tanh},
        tensorboard_log=str(out_dir / "tensorboard") if out_dir is not None and config.tensorboard else None,
        seed=config.seed,
        device="cpu",
        verbose=0,
        **kwargs,
    )


def learn(
    config: TrainConfig,
    out_dir: str | Path | None,
    make_model: Callable[[DummyVecEnv, Path | None], MaskablePPO] | None = None,
    faults: FaultModel | None = None,
    provenance: dict[str, Any] | None = None,
    progress_bar: bool = True,
    log: Callable[[str], None] = print,
    extra_callbacks: list[BaseCallback] | None = None,
    make_vec: Callable[[list[float]], VecEnv] | None = None,
    make_evaluation: Callable[[list[dict[str, Any]], Callable[[str], None]], GreedyEvaluation] | None = None,
    resume: Checkpoint | None = None,
    router_for: RouterFactory | None = None,
) -> TrainResult:
    """Train a model from ``make_model(env, out_dir)`` for ``config.steps`` steps; write the run to ``out_dir``.

    ``faults`` (default: none) are drawn in the training environments but a share
    ``config.fault_free_share`` of them, as fault-tolerant fine-tuning does. ``make_vec(clock)`` and
    ``make_evaluation(curve, log)`` replace the training environments and the evaluation callback
    (the multi-agent form, ``multi_agent.learn_multi_agent``). ``config.checkpoint_every`` steps
    write a checkpoint into ``out_dir/checkpoints``; ``resume`` (a MaskablePPO checkpoint of this
    config) continues from its model, curve and times up to the same ``config.steps`` in total:
    the environments start afresh, so the rest of the run is not the one the interrupted run would have made.
    ``router_for`` plans the routes of the hop task (``config.route``).
    """
    th.set_num_threads(1)
    out = Path(out_dir) if out_dir is not None else None
    clock = [0.0]
    env = make_vec(clock) if make_vec is not None else make_vec_env(config, clock, faults, router_for)
    curve: list[dict[str, Any]] = []
    before_s = 0.0  # wall time of the run before the checkpoint resumed from
    if resume is not None:
        model = MaskablePPO.load(resume.model, env=env, device="cpu")
        curve.extend(resume.state.get("curve", []))
        before_s, clock[0] = float(resume.state.get("wall_s", 0.0)), float(resume.state.get("env_s", 0.0))
    else:
        model = make_model(env, out) if make_model is not None else build_model(env, out, config)
    if model.tensorboard_log is None:
        model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's own leaves an empty /tmp/SB3-<time> per run
    evaluation = (
        make_evaluation(curve, log)
        if make_evaluation is not None
        else GreedyEvaluation(config, config.eval_every, curve, log, snapshot=out / "latest-policy.npz" if out else None)
    )
    start = time.perf_counter()

    def checkpoint_state(steps: int) -> dict[str, Any]:
        return {
            "config": _jsonable(asdict(config)),
            "provenance": provenance or {},
            "curve": curve,
            "wall_s": before_s + time.perf_counter() - start,
            "env_s": clock[0],
        }

    checkpoints = (
        [AtomicCheckpoint(config.checkpoint_every, env.num_envs, out, checkpoint_state)]
        if out is not None and config.checkpoint_every
        else []
    )
    callbacks = CallbackList(
        [
            EntropySchedule(config.ent_coef_start, config.ent_coef_end, config.steps),
            evaluation,
            *checkpoints,
            *(extra_callbacks or []),
        ]
    )
    remaining = config.steps - int(model.num_timesteps)
    if remaining > 0:
        model.learn(remaining, callback=callbacks, progress_bar=progress_bar, reset_num_timesteps=resume is None)
    else:
        evaluation.init_callback(model)
    wall = before_s + time.perf_counter() - start
    evaluation.num_timesteps = model.num_timesteps
    if evaluation.last is None or curve[-1]["steps"] != model.num_timesteps:
        evaluation.evaluate_now()
    final = evaluation.last
    assert final is not None
    policy = export_actor(
        model.policy,
        evaluation.env.observer.layout,
        {
            "trained": {
                "scenario": config.scenario,
                "steps": int(model.num_timesteps),
                "seed": config.seed,
                **(provenance or {}),
            }
        },
    )
    size = 0
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_output(out / "model.zip", "wb") as handle:
            model.save(handle)
        size = policy.save(out / "policy.npz")
        summary = {
            "schema": TRAIN_SCHEMA,
            "config": _jsonable(asdict(config)),
            "final": final.to_json(),
            "wall_s": wall,
            "env_s": clock[0],
            "env_share": clock[0] / wall if wall else None,
            "policy_bytes": size,
            "curve": curve,
        }
        write_json(out / "training.json", summary)
    return TrainResult(model, policy, final, curve, wall, clock[0], size)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=list))

"""``catomnav train``: train the navigation policy with MaskablePPO and export it for the firmware."""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path

from ..console import (
    UsageError,
    as_usage_error,
    float_range,
    int_range,
    max_steps,
    output_dir,
    progress,
    seed,
    stderr,
    stdout,
    table,
)
from ..sim.multi_navigation_env import MultiNavigationEnv, MultiRewardConfig
from ..sim.observation import LAYOUTS
from ..sim.scenarios import get_scenario

TRAIN_STEPS = 200_000  # default --steps of `train`
RESUME_FLAGS = ("out", "checkpoint_every", "no_progress")  # training flags that --resume accepts


def add_training_arguments(p: argparse.ArgumentParser, steps: int, out_required: bool = True) -> None:
    """Arguments shared by ``train`` and ``finetune``; defaults are TrainConfig's."""
    p.add_argument("--scenario", default="paper-3mm", help="scenario to train on (default: paper-3mm)")
    p.add_argument("--steps", type=int_range(1, 10**9), default=steps, help=f"environment steps (default: {steps:,})")
    p.add_argument("--seed", type=seed, default=0, help="seed of the run: same seed, same policy (default: 0)")
    p.add_argument(
        "--out",
        type=output_dir,
        required=out_required,
        metavar="DIR",
        help="directory for model.zip, policy.npz, training.json, curve PNG" + ("" if out_required else " (or --resume DIR)"),
    )
    p.add_argument("--n-envs", type=int_range(1, 256), default=8, help="environments stepped together (default: 8)")
    p.add_argument("--gamma", type=float_range(0.0, 1.0, above=True), default=0.9, help="discount (default: 0.9)")
    p.add_argument(
        "--learning-rate", type=float_range(0.0, 1.0, above=True), default=3e-4, help="Adam learning rate (default: 3e-4)"
    )
    p.add_argument(
        "--ent-coef", type=float_range(0.0, 10.0), default=0.02, help="initial entropy bonus, decayed to 0 (default: 0.02)"
    )
    p.add_argument(
        "--reward-scale",
        type=float_range(0.0, 1000.0, above=True),
        default=0.01,
        help="learner's reward scale (default: 0.01)",
    )
    p.add_argument("--start", choices=("fixed", "goals"), default="fixed", help="fixed start, or random starts among goals")
    p.add_argument("--layout", choices=tuple(LAYOUTS), default="local-v1", help="observation layout (default: local-v1)")
    p.add_argument("--max-steps", type=max_steps, default=50, help="step limit of an episode (default: 50)")
    p.add_argument(
        "--extra-scenario",
        action="append",
        default=[],
        metavar="NAME",
        help="also train on this scenario, from random starts among its goals (repeatable; for other scaffolds)",
    )
    p.add_argument(
        "--extra-envs", type=int_range(0, 255), default=0, help="environments given to the extra scenarios (default: 0)"
    )
    p.add_argument("--extra-max-steps", type=max_steps, default=100, help="step limit in the extra scenarios (default: 100)")
    p.add_argument(
        "--route",
        choices=("direct", "mm"),
        default="direct",
        help="direct: the extra scenarios pose the goal (default); mm: the hop task, their episodes follow the"
        " planner's meta-module route (scaffolds only)",
    )
    p.add_argument(
        "--eval-every", type=int_range(1, 10**9), default=10_000, help="steps between greedy evaluations (default: 10,000)"
    )
    p.add_argument("--tensorboard", action="store_true", help="also write TensorBoard logs to DIR/tensorboard")
    p.add_argument(
        "--checkpoint-every",
        type=int_range(0, 10**9),
        default=0,
        metavar="STEPS",
        help="write a checkpoint to DIR/checkpoints every STEPS environment steps (default: 0, none)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train the 64x64 navigation policy (MaskablePPO; needs the train extra)",
        description="Train a MaskablePPO policy (MultiInputPolicy, 64x64 tanh actor and critic) on the A*-distance"
        " shaped reward, evaluate it greedily on every goal as it learns, and write DIR/model.zip (SB3),"
        " DIR/policy.npz (the numpy firmware form), DIR/training.json and DIR/learning_curve.png.",
    )
    add_training_arguments(p, TRAIN_STEPS, out_required=False)
    p.add_argument(
        "--resume",
        type=output_dir,
        metavar="RUN_DIR",
        help="continue RUN_DIR's interrupted run from its newest checkpoint, with its own settings, to its --steps",
    )
    p.add_argument(
        "--multi-agent",
        action="store_true",
        help="PettingZoo form: one policy shared by --agents Catoms navigating at once (--steps counts agent-steps)",
    )
    p.add_argument(
        "--agents", type=int_range(1, 1_000), metavar="N", help="Catoms navigating at once, with --multi-agent (default: 4)"
    )
    p.add_argument(
        "--conflict-penalty",
        type=float_range(0.0, 1000.0),
        metavar="C",
        help="cost of a motion lost to another Catom, with --multi-agent (default: 0.5)",
    )
    p.set_defaults(run=run)


def config_from(args: argparse.Namespace):
    from ..policies.training import TrainConfig

    if args.tensorboard and importlib.util.find_spec("tensorboard") is None:
        raise UsageError("--tensorboard needs the tensorboard package: pip install tensorboard")
    if bool(args.extra_scenario) != bool(args.extra_envs) or not 0 <= args.extra_envs < args.n_envs:
        raise UsageError("--extra-scenario and --extra-envs go together, with fewer extra environments than --n-envs")
    for name in [args.scenario, *args.extra_scenario]:
        get_scenario(name)
    if args.route != "direct" and not args.extra_scenario:
        raise UsageError("--route mm trains on the extra scenarios: give --extra-scenario and --extra-envs")
    for name in args.extra_scenario if args.route != "direct" else ():
        if get_scenario(name).scaffold is None:
            raise UsageError(f"--route mm needs scenarios made of meta-modules; {name} has none")
    return TrainConfig(
        scenario=args.scenario,
        steps=args.steps,
        seed=args.seed,
        n_envs=args.n_envs,
        gamma=args.gamma,
        learning_rate=args.learning_rate,
        ent_coef_start=args.ent_coef,
        reward_scale=args.reward_scale,
        start=args.start,
        layout=args.layout,
        max_steps=args.max_steps,
        eval_every=args.eval_every,
        tensorboard=args.tensorboard,
        checkpoint_every=args.checkpoint_every,
        extra_scenarios=tuple(args.extra_scenario),
        extra_envs=args.extra_envs,
        extra_max_steps=args.extra_max_steps,
        route=args.route,
    )


def hop_router(env):
    """The planner's MM route on an environment's scaffold: the router of the hop task (``--route mm``)."""
    from ..planner.mm_route import HopGraph

    assert env.scenario.scaffold is not None
    return HopGraph.build(env.scenario.scaffold, env.graph)


def training_modules():
    """Import the torch side, with a clear message when the train extra is missing."""
    try:
        from ..policies import training
    except ImportError as error:
        raise UsageError(f"training needs the train extra ({error.name} is missing): pip install -e '.[train]'") from None
    return training


@contextmanager
def step_progress(args: argparse.Namespace, total: int, done: int = 0) -> Iterator[dict]:
    """``learn``'s progress arguments: SB3's bar on a terminal, progress lines elsewhere, nothing with --no-progress."""
    if args.no_progress or stderr.is_terminal:
        yield {"progress_bar": not args.no_progress}
        return
    from ..policies.training import StepsProgress

    with progress() as lines:
        task = lines.add_task("environment steps", total=total, completed=done)
        yield {"progress_bar": False, "extra_callbacks": [StepsProgress(lambda n: lines.update(task, completed=n))]}


def report(result, out: Path) -> None:
    from ..runners.plots import plot_learning_curve

    plot_learning_curve(result.curve, out / "learning_curve.png")
    final = result.final
    rows = [
        ("success rate", f"{final.success_rate:.0%}"),
        ("mean length", f"{final.mean_length:.3f}" if final.mean_length is not None else "-"),
        ("A* mean length", f"{final.astar_mean_length:.3f}"),
        ("goals at the A* length", f"{final.optimal_goals}/{len(final.per_goal)}"),
        ("wall time", f"{result.wall_s:.1f} s"),
        ("time in the environment", f"{result.env_s:.1f} s ({result.env_s / result.wall_s:.0%})"),
        ("exported policy", f"{out / 'policy.npz'} ({result.policy_bytes:,} bytes)"),
    ]
    stdout.print(table("training result", ["", "value"], rows))


def run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        return run_resume(args)
    if args.out is None:
        raise UsageError("the following arguments are required: --out (or --resume RUN_DIR)")
    if args.multi_agent:
        return run_multi_agent(args)
    if args.agents is not None or args.conflict_penalty is not None:
        raise UsageError("--agents and --conflict-penalty need --multi-agent")
    training = training_modules()
    config = config_from(args)
    out = Path(args.out)
    with step_progress(args, config.steps) as shown:
        result = training.learn(config, out, log=lambda line: stdout.print(line), router_for=hop_router, **shown)
    report(result, out)
    return 0


def run_resume(args: argparse.Namespace) -> int:
    """``train --resume RUN_DIR``: the newest checkpoint's model, settings and curve, trained on to its step count."""
    if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
        raise UsageError("--resume RUN_DIR writes into RUN_DIR: drop --out or give the same directory")
    if args.multi_agent:
        raise UsageError("--resume continues a single-agent run; --multi-agent runs cannot be resumed")
    probe = argparse.ArgumentParser(add_help=False)
    add_training_arguments(probe, TRAIN_STEPS, out_required=False)
    given = [k for k, v in vars(probe.parse_args([])).items() if k not in RESUME_FLAGS and getattr(args, k) != v]
    if given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise UsageError(f"--resume continues with the run's own settings: drop {flags}")
    training = training_modules()
    from ..policies.checkpoints import CheckpointError, latest_checkpoint

    with as_usage_error(CheckpointError):
        checkpoint = latest_checkpoint(args.resume)
    if checkpoint.state.get("provenance", {}).get("finetuned_from"):
        raise UsageError(f"{checkpoint.model}: a finetune checkpoint; --resume continues `catomnav train` runs only")
    with as_usage_error(ValueError):
        config = training.TrainConfig.from_json(checkpoint.state.get("config"))
    if isinstance(config.reward, MultiRewardConfig):
        raise UsageError(f"{checkpoint.model}: a --multi-agent checkpoint; --multi-agent runs cannot be resumed")
    if args.checkpoint_every:
        config = replace(config, checkpoint_every=args.checkpoint_every)
    out = Path(args.resume)
    stdout.print(f"resuming {out} from {checkpoint.model.name}: {checkpoint.steps:,} of {config.steps:,} steps done")
    with step_progress(args, config.steps, checkpoint.steps) as shown:
        result = training.learn(
            config, out, log=lambda line: stdout.print(line), resume=checkpoint, router_for=hop_router, **shown
        )
    report(result, out)
    return 0


def run_multi_agent(args: argparse.Namespace) -> int:
    """``train --multi-agent``: MaskablePPO on every agent's transitions, one shared policy."""
    training_modules()
    from ..policies.multi_agent import learn_multi_agent

    agents = 4 if args.agents is None else args.agents
    config = config_from(args)
    if args.conflict_penalty is not None:
        config = replace(config, reward=MultiRewardConfig(**asdict(config.reward), conflict_penalty=args.conflict_penalty))
    check_room(args.scenario, agents)
    out = Path(args.out)
    with step_progress(args, config.steps) as shown:
        result = learn_multi_agent(config, agents, out, log=lambda line: stdout.print(line), **shown)
    final = result.final
    rows = [
        ("agents", final.agents),
        ("success rate", f"{final.success_rate:.0%}"),
        ("all agents arrived", f"{final.all_arrived:.0%} of {final.episodes} episodes"),
        ("makespan", "-" if final.makespan is None else f"{final.makespan:.1f} steps"),
        ("motions per episode", f"{final.sum_of_motions:.1f}"),
        ("conflicts per episode", f"{final.conflicts:.1f}"),
        ("wall time", f"{result.wall_s:.1f} s"),
        ("time in the environment", f"{result.env_s:.1f} s ({result.env_s / result.wall_s:.0%})"),
        ("exported policy", f"{out / 'policy.npz'} ({result.policy_bytes:,} bytes)"),
    ]
    stdout.print(table("multi-agent training result", ["", "value"], rows))
    return 0


def check_room(scenario: str, agents: int) -> None:
    """A usage error, before any work, if the scenario cannot hold that many navigating Catoms."""
    if agents < 1:
        raise UsageError("--agents must be at least 1")
    with as_usage_error():
        MultiNavigationEnv(scenario, agents)

"""``catomnav finetune``: fault-tolerant fine-tuning with a KL penalty toward the pre-trained policy."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ..console import add_fault_placement_arguments, fault_count, float_range, probability, stdout
from .train import add_training_arguments, config_from, hop_router, report, step_progress, training_modules


def _fault_count(text: str) -> int | tuple[int, int]:
    low, _, high = text.partition("-")
    count = (fault_count(low), fault_count(high)) if high else fault_count(low)
    if (min(count) if isinstance(count, tuple) else count) < 1:
        raise argparse.ArgumentTypeError("the fault count must be at least 1")
    if isinstance(count, tuple) and count[0] > count[1]:
        raise argparse.ArgumentTypeError(f"{text!r}: the range LOW-HIGH needs LOW <= HIGH")
    return count


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "finetune",
        help="fine-tune a policy on random faults, with a KL penalty toward the pre-trained policy",
        description="Continue MaskablePPO from a pre-trained policy on episodes with random faults (placed on the"
        " paths the pre-trained policy takes without faults, the paper's protocol), adding"
        " kl-coef * KL(pi_ref || pi) over the masked action distributions to the loss so that the fault-free"
        " routes are kept. From a run directory the SB3 model (actor and critic) is continued; from a policy file or"
        " 'default' only the actor is known and the critic starts fresh. Same outputs as `train`.",
    )
    p.add_argument("--from", dest="source", default="default", help="run directory, policy.npz, or 'default'")
    p.add_argument("--faults", type=_fault_count, default=(1, 3), metavar="K", help="faults per episode, K or LOW-HIGH (1-3)")
    add_fault_placement_arguments(p)
    p.add_argument(
        "--extra-faults",
        action="store_true",
        help="every other extra-scenario environment draws the faults too (on its A* path); default: they stay fault-free",
    )
    p.add_argument("--fault-free-share", type=probability, default=0.2, help="share of fault-free environments (default: 0.2)")
    p.add_argument("--kl-coef", type=float_range(0.0, 1000.0), default=0.05, help="weight of the KL penalty (default: 0.05)")
    add_training_arguments(p, 300_000)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    training_modules()
    from ..policies.kl_finetune import finetune

    config = replace(
        config_from(args),
        fault_count=args.faults,
        fault_kind=args.kind,
        fault_protocol=args.protocol,
        mid_episode=args.mid_episode,
        fault_free_share=args.fault_free_share,
        extra_faults=args.extra_faults,
    )
    out = Path(args.out)
    with step_progress(args, config.steps) as shown:
        result = finetune(config, args.source, args.kl_coef, out, log=stdout.print, router_for=hop_router, **shown)
    report(result, out)
    return 0

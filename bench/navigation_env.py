"""Navigation environment: steps per second of the single env (random valid actions), with and without faults."""

from __future__ import annotations

import numpy as np
from common import best_rate, report

from catomnav.sim.fault_model import FaultModel
from catomnav.sim.navigation_env import NavigationEnv


def steps_per_second(env: NavigationEnv, steps: int = 20_000) -> dict[str, float]:
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def run() -> int:
        for _ in range(steps):
            mask = env.action_masks()
            action = int(np.argmax(rng.random(mask.size) * mask))
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return steps

    return best_rate(run, repeats=3)


def main() -> None:
    clean = steps_per_second(NavigationEnv("paper-3mm"))
    faulty = steps_per_second(NavigationEnv("paper-3mm", fault_model=FaultModel((1, 3), "connector", "on-path")))
    large = steps_per_second(NavigationEnv("scaffold-5x5x5", start="goals", max_steps=100))
    report(
        "navigation_env",
        [
            ("paper-3mm, no faults (steps/s)", f"{clean['best_per_s']:,.0f}", ">= 20,000 (VisibleSim-driven: ~30)"),
            ("paper-3mm, 1-3 connector faults per episode", f"{faulty['best_per_s']:,.0f}", ""),
            ("scaffold-5x5x5, random starts (steps/s)", f"{large['best_per_s']:,.0f}", ""),
        ],
        {"paper_3mm": clean, "paper_3mm_faults": faulty, "scaffold_5x5x5": large},
    )


if __name__ == "__main__":
    main()

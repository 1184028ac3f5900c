"""Reconfiguration Catoms in OS processes of their own, over a closed Zenoh hub: the same run as in memory."""

from __future__ import annotations

import os
import signal

from catomnav.runners.reconfiguration import Reconfiguration, ReconfigureConfig, run_reconfiguration


def _counts(result) -> tuple:  # type: ignore[no-untyped-def]
    messages = result.to_json()["messages"]
    return result.time_steps, result.motions, messages["total"], messages["bytes"], messages["by_kind"]


def test_catoms_in_two_processes_make_the_same_rounds_motions_and_messages_as_in_memory():
    memory = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", method="rl"))
    apart = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", method="rl", transport="zenoh", processes=2))
    assert memory.success and apart.success
    assert _counts(apart) == _counts(memory)
    assert apart.policy_legs == memory.policy_legs and apart.to_json()["messages"]["dropped"] == {}


def test_a_catom_process_killed_mid_run_turns_its_catoms_into_dead_modules():
    run = Reconfiguration(ReconfigureConfig(scenario="tower-to-row", transport="zenoh", processes=2, stall_rounds=30))
    killed: list[int] = []

    def kill_one(rounds: int, moved: int, units: int) -> None:
        if rounds == 20 and not killed:
            assert run.processes is not None
            child = run.processes.children[1]
            killed.extend(child.ids)
            os.kill(child.proc.pid, signal.SIGKILL)

    result = run.run(kill_one)
    assert killed and run.authority is not None
    assert set(killed) <= run.authority.dead and not set(killed) & run.authority.live
    assert not result.success and result.stall is not None
    assert any("their process ended" in f for f in result.faults)

"""The runners, below the CLI: the launcher of a navigation, the round loop of a reconfiguration, the comparison, progress.

They may import messaging, sim, planner, policies and modules; the CLI (``catomnav.commands``)
imports them and only parses flags and prints. Nothing here imports the CLI.
"""

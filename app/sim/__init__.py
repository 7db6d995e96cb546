"""The device simulator: a scenario's compass, GPS and ACU, speaking the hardware's wire formats.

- :class:`Simulator` (pure, stepped through simulated time): ``step_until(t)`` -> lines,
  ``take_truth()`` -> ground truth, ``controls`` -> the demo's knobs.
- :class:`SimulatorServer` (asyncio): real-time pacing onto ptys and TCP servers.
- :func:`load_scenario` / :func:`list_scenarios`: the TOML scenarios in ``scenarios/``.

See docs/simulator.md.
"""

from app.sim.scenario import Scenario, ScenarioError, list_scenarios, load_scenario
from app.sim.serve import SimulatorServer
from app.sim.simulator import ROLES, Controls, Simulator, TruthSample

__all__ = [
    "ROLES",
    "Controls",
    "Scenario",
    "ScenarioError",
    "Simulator",
    "SimulatorServer",
    "TruthSample",
    "list_scenarios",
    "load_scenario",
]

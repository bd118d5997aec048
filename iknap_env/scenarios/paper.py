"""Scenario ``paper``: as close to the iKnap paper's setting (Sec. V) as the simulator allows.

* Humans react to robots: ORCA among all agents (Sec. V-F: "respond dynamically to both the
  environment and other agents"), ``humans.avoid_robots = "all"``. Robots never rely on it.
* No blind-corner caution: the paper's robots have no rule for aisle mouths, so the blind-spot
  rule checks no path at all (``nav.corner_lookahead = 0``: no sample is probed, so there is
  neither a stop nor a creep; ``nav.corner_stop_s = 0`` alone would only drop the wait after
  the stop, not the stop).
* The paper's predicted-collision deceleration (Sec. V-E: "if a collision is predicted, the
  robot decelerates linearly or stops until its confidence threshold path is clear"): conflicts
  predicted anywhere within the horizon slow the robot (``nav.anticipation = 0.5``: never below
  half speed for a conflict beyond stopping distance; within it, the robot stops), the safety
  radius grown by ``k_sigma`` σ of the belief (the confidence threshold).
* The paper's best prediction horizon, about 7 s (Sec. V-F, Fig. 4c): ``horizon_s = 7``.

Team size, budget and sensing are the installed defaults (12 robots, 18 workers, B = 15, 5 m).
None of these values was chosen by how any selector does here; they are read off the paper.
"""

from __future__ import annotations

from iknap_env.scenarios import register
from iknap_env.scenarios.base import Scenario


@register
class Paper(Scenario):
    name = "paper"
    description = "the paper's setting: humans avoid all robots, no corner stop, 7 s horizon"
    overrides = {
        "humans.avoid_robots": "all",
        "nav.corner_stop_s": 0.0,
        "nav.corner_lookahead": 0.0,
        "nav.anticipation": 0.5,
        "horizon_s": 7.0,
    }

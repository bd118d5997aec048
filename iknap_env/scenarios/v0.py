"""Scenario ``v0``: the first release's world.

8 robots, 12 workers, B = 60 per cycle, 6 m sensing, a 2 s stop at blind intersections, 3 s
collision recovery, no anticipation, humans that ignore robots. At this point the budget binds
nothing and the sharing selectors tie (README "Scenarios"). Every field that a later world
changed is listed, so this world stays exactly reproducible (``tests/test_world_versions.py``).
"""

from __future__ import annotations

from iknap_env.scenarios import register
from iknap_env.scenarios.base import Scenario


@register
class V0(Scenario):
    name = "v0"
    description = "first release: 8 robots + 12 workers, B = 60, 6 m sensing, 2 s corner stop"
    overrides = {
        "n_robots": 8, "n_humans": 12, "bandwidth": 60.0,
        "sensors.max_range": 6.0, "nav.corner_stop_s": 2.0, "robots.recovery_s": 3.0,
        "nav.anticipation": 0.0, "humans.avoid_robots": "none",
    }

"""Scenario ``v1``: the installed defaults (``EnvConfig()``).

12 robots, 18 workers, B = 15 per cycle, 5 m sensing, a 4 s stop at blind intersections, 5 s
collision recovery, humans that ignore robots. Its constants were chosen by paired screens on
training seeds with the aoi selector among the arms, so it is a world fitted to a selector's
strength: read its conclusions beside the other scenarios' (README "Scenarios").
"""

from __future__ import annotations

from iknap_env.scenarios import register
from iknap_env.scenarios.base import Scenario


@register
class V1(Scenario):
    name = "v1"
    description = "defaults: 12 robots + 18 workers, B = 15, 5 m sensing, 4 s corner stop"
    overrides = {}

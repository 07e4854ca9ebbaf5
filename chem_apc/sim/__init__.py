"""Plant simulation: integrates any model of the model core."""

from chem_apc.sim.schedule import DisturbanceEvent, DisturbanceSchedule
from chem_apc.sim.simulator import PlantSimulator, SimStep

__all__ = ["DisturbanceEvent", "DisturbanceSchedule", "PlantSimulator", "SimStep"]

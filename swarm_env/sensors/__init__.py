"""Sensors: what each robot measures, declared as observation fields (see :mod:`.base`).

=========================  ===============================================  ====================
sensor                     fields                                           role
=========================  ===============================================  ====================
:class:`Odometry`          ``position``, ``velocity``                       the robot's own state
:class:`CostSensor`        ``cost``                                         the cost field here
:class:`SectorRangeSensor` ``sector_distance``, ``sector_direction``,       obstacles, robots
                           ``sector_present`` (group ``sectors``), and      and walls in range
                           ``sector_robot_distance`` with ``robot_ranges``
=========================  ===============================================  ====================

A robot's observation is, in order: its odometry, its robot model's state (``last_command``
…), its cost reading, the swarm memory (personal and global bests), then its exteroceptive
sensors: by default one sector range sensor; ``parallel_env(sensors=[...])`` replaces that list
(``[SectorRangeSensor(), MySensor()]`` keeps the sector sensor and adds one, in that order).
Odometry and the cost reading feed the memory (eqs. 4–5).

Imperfect sensing (SPEC section 10.3), every option 0 (off) by default and a flat env keyword
(``parallel_env(range_noise=0.1)``, ``--range-noise 0.1``):

==================  =====================  ==================================================
option              sensor                 what is corrupted (its own random stream)
==================  =====================  ==================================================
``range_noise``     SectorRangeSensor      each present sector's distance, + N(0, σ²), m
``sector_dropout``  SectorRangeSensor      each sector lost with this probability per step
``position_noise``  Odometry               the measured position (fed to the memory), m
``cost_noise``      CostSensor             the cost reading (fed to the memory)
==================  =====================  ==================================================
"""

from swarm_env.sensors.base import Sensor
from swarm_env.sensors.cost import CostSensor
from swarm_env.sensors.odometry import Odometry
from swarm_env.sensors.sectors import SectorRangeSensor, SectorReadings, SectorScanner

__all__ = ["CostSensor", "Odometry", "SectorRangeSensor", "SectorReadings", "SectorScanner",
           "Sensor"]

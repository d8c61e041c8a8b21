"""fleetform: formation building for fleets of identical robots that see each other with cameras.

The method is Wang et al., "Formation building and collision avoidance for a fleet of NAOs based on
optical sensor with local positions and minimum communication", Sci China Inf Sci 62(5), 2019.

Stages, data flowing one way::

    sim/ or naoqi/ -> vision/ -> localize/ -> plan/ -> control/

``import fleetform`` is light: it imports no stage. Import the stage you need, for example
``from fleetform.plan import plan_formation``.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]

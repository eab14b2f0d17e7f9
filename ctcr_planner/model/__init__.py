"""CTCR equilibrium model of the paper's section 2 (eqs. 2-7) and the FTL curve (13)-(14).

No ROS here. ``load_robot`` reads a robot YAML (SI units), ``KinematicsModel`` builds the
discretised BVP residual and the forward kinematics (``shared_model``: one per process, robot and
options), ``FollowTheLeaderCurve`` the reference curve; ``primitives``, ``mesh`` and ``scene`` the
obstacles of a scene with exact distances (issue 21).
"""

from .ftl import FollowTheLeaderCurve
from .kinematics import Backbone, KinematicsError, KinematicsModel, shared_model
from .robot import Robot, Tube, load_robot

__all__ = ["Tube", "Robot", "load_robot", "KinematicsModel", "Backbone", "KinematicsError",
           "shared_model", "FollowTheLeaderCurve"]

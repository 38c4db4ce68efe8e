"""The robot model that every role shares: a differential-drive robot's geometry, motor limits and the
unicycle kinematics of its wheels (Section II-A.1, IV-B.1). The world integrates it, the ground robot
maps its reference point's velocity onto it, and the aerial robot bounds the team's speed by it."""

from skyherd.model.diffdrive import SCARAB, DiffDrive, unicycle_to_wheels, wheels_to_unicycle

__all__ = ["SCARAB", "DiffDrive", "unicycle_to_wheels", "wheels_to_unicycle"]

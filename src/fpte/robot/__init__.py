"""The arm + hand: description, kinematics (one tree: `chain`; the robot core `RobotCore` with
its compiled backend `numba_kinematics` and its torch backend `torch_kinematics`; the
MuJoCo-batched `BatchKinematics` for simulation), IK, rotations, collision spheres."""

from fpte.robot.chain import ChainView as ChainView
from fpte.robot.chain import KinematicTree as KinematicTree
from fpte.robot.core import RobotCore as RobotCore
from fpte.robot.core import robot_core as robot_core
from fpte.robot.kinematics import BatchKinematics as BatchKinematics
from fpte.robot.kinematics import JacobianResult as JacobianResult
from fpte.robot.kinematics import KinematicsResult as KinematicsResult
from fpte.robot.lbr4_allegro import Lbr4AllegroConfig as Lbr4AllegroConfig
from fpte.robot.robot_model import CollisionSpheres as CollisionSpheres
from fpte.robot.robot_model import RobotModel as RobotModel

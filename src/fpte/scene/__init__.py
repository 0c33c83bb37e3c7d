"""The world: table, obstacles, objects, fixed depth camera, point clouds."""

from fpte.scene.randomization import CameraNoise as CameraNoise
from fpte.scene.randomization import RandomizationConfig as RandomizationConfig
from fpte.scene.randomization import SceneRandomization as SceneRandomization
from fpte.scene.randomization import apply_camera_noise as apply_camera_noise
from fpte.scene.randomization import draw_randomization as draw_randomization
from fpte.scene.scene_config import BoxObstacle as BoxObstacle
from fpte.scene.scene_config import CameraConfig as CameraConfig
from fpte.scene.scene_config import ObjectPlacement as ObjectPlacement
from fpte.scene.scene_config import PlacementConfig as PlacementConfig
from fpte.scene.scene_config import SceneConfig as SceneConfig
from fpte.scene.scene_config import TableConfig as TableConfig
from fpte.scene.scene_config import shelf_obstacles as shelf_obstacles

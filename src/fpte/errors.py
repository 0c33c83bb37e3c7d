"""One exception hierarchy for fpte.

Every error fpte raises on bad input derives from :class:`FpteError`, so a caller can catch
``FpteError`` once. Messages say what was wrong and what to do about it.
"""

from __future__ import annotations


class FpteError(Exception):
    """Base class of every error fpte raises deliberately."""


class ConfigError(FpteError, ValueError):
    """A configuration value is out of range or inconsistent."""


class ShapeError(FpteError, ValueError):
    """An array has the wrong shape or dtype."""


class NonFiniteError(FpteError, ValueError):
    """An array holds NaN or infinite values where finite numbers are required."""


class RobotModelError(FpteError):
    """A robot description is malformed (missing joints, sites, inconsistent limits)."""


class JointLimitError(FpteError, ValueError):
    """A configuration or trajectory leaves the robot's joint limits."""


class SceneError(FpteError):
    """A scene cannot be built as asked (object off the table, unknown object, ...)."""


class MeshError(SceneError):
    """A mesh file is missing, unreadable, empty or degenerate."""


class PerceptionError(FpteError):
    """A point cloud cannot be produced or used (empty, all NaN, object not visible)."""


class TrajectoryError(FpteError, ValueError):
    """A trajectory is malformed: wrong shape, non-finite, outside limits."""


class PlanningError(FpteError):
    """A planning problem is malformed (bad targets, start state in collision, ...)."""


class StartStateError(PlanningError):
    """The robot's start state already touches the (observed) world: nothing can be planned
    from it; a scene with such a placement is redrawn by the data engine and by `fpte eval`."""


class NoGraspError(PlanningError):
    """A decision that executes nothing: no collision-free trajectory, or abstention."""


class DataError(FpteError):
    """A dataset or shard is missing, corrupt, or of another schema version."""


class SchemaVersionError(DataError):
    """A shard was written with a schema version this fpte cannot read."""


class ModelError(FpteError):
    """A learned model's weights are missing, corrupt or do not match its config."""


class DecisionFileError(DataError):
    """A saved-decision file is missing, of another format or version, or inconsistent."""


class ViewerError(FpteError):
    """The viewer cannot start or show what was asked (port in use, nothing to show, ...)."""


class SanityError(FpteError, ValueError):
    """Input that no real scene can produce (a cloud in millimetres, a mirrored base, a start
    state outside the joint limits, ...), refused by the safety gate before anything is planned.
    ``check`` names the gate check and ``exit_code`` is the status `fpte grasp` exits with
    (the table in docs/pipeline.md)."""

    def __init__(self, check: str, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.check = check
        self.exit_code = exit_code

    def __reduce__(self) -> tuple[type[SanityError], tuple[str, str, int]]:  # picklable for workers
        return (type(self), (self.check, str(self), self.exit_code))


class SanityWaivedWarning(UserWarning):
    """A gate check that would have refused the input was waived on request."""

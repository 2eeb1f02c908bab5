"""The package's exception classes, in one leaf module that imports nothing of the package.

Every message is one line meant for the user: the file or key, the value, what is allowed and a
hint. The command line maps them to exit codes: :class:`SceneError` and :class:`PipelineError`
(bad input: 2), :class:`StageNotAvailable` (3), :class:`StageFailed` and :class:`DemError` (a
failure while running: 1). The old locations (``multiscale.scene.SceneError``,
``multiscale.pipeline.PipelineError``, ``multiscale.dem.liggghts.DemError`` ...) re-export these
same classes.
"""

from __future__ import annotations

__all__ = ["SceneError", "InputDataError", "PipelineError", "RunDirLocked", "StageNotAvailable", "StageFailed",
           "DemError", "DeclarationError", "UndeclaredSceneKey", "TooFewSlabs", "BeyondExpansion"]


class SceneError(ValueError):
    """A scene that cannot be run; the message is one line meant for the user."""


class InputDataError(SceneError):
    """A file the scene names holds data that cannot be used (found while a stage reads it): bad
    input like a bad scene (exit 2), the message naming the scene key and the file."""


class TooFewSlabs(ValueError):
    """A specimen too thin along the axis for a rotation profile of 3 slabs or more (its slab width,
    or the platens' layers left out, leave fewer): ``multiscale.band.detect``'s refusal, which the
    cells stage names as the scene's specimen."""


class BeyondExpansion(ValueError):
    """A contact fabric too anisotropic for the second-order expansion of ``multiscale.homogenize.
    stress_fabric`` (its expanded density falls too low somewhere on the sphere); the topology stage
    records no decomposition for that slab."""


class PipelineError(ValueError):
    """A run that cannot start as asked (a user error: wrong directory, unknown stage)."""


class RunDirLocked(PipelineError):
    """Another live process holds the run directory's lock."""


class StageNotAvailable(RuntimeError):
    """A stage that is not implemented yet; nothing is written for it."""


class StageFailed(RuntimeError):
    """A stage raised while running; its partial output was discarded."""


class DemError(RuntimeError):
    """LIGGGHTS is missing, failed, or stopped before its end; the message holds its last log lines."""


class DeclarationError(RuntimeError):
    """A stage declaration that the engine cannot use (unknown scene key, unknown input stage)."""


class UndeclaredSceneKey(DeclarationError):
    """A stage read a scene key that its declaration does not list, so a change of that key would
    silently reuse a stale result."""

"""Errors that the command line reports as one line, without a traceback."""

from __future__ import annotations


class BeamtracerError(Exception):
    """Base class: a problem with the user's input or environment, not a bug."""


class BackendError(BeamtracerError):
    """Dr.Jit cannot run the chosen backend (missing or too old libLLVM, no GPU)."""


class SceneError(BeamtracerError):
    """A scene file is malformed or describes an invalid scene.

    The message names the file and the field, e.g.
    ``scenes/room.json: objects[3].material: unknown material 'glas'``.
    """

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field, self.message = source, field, message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


class SettingsError(BeamtracerError):
    """An impossible setting (grid 0, subdiv 3, negative size, unknown method)."""


def one_of(flag: str, value, choices: tuple):
    """``value`` if it is one of ``choices``, else a :class:`SettingsError` naming ``flag``."""
    if value not in choices:
        raise SettingsError(f"{flag} must be one of {', '.join(choices)}, got {value!r}")
    return value

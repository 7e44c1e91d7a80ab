"""The errors of the study model: a study folder or record that cannot be used."""
from __future__ import annotations

from app.core.errors import ArmcapError


class ProjectError(ArmcapError):
    """A study folder or record that cannot be used, with the reason."""


class NewerSchemaError(ProjectError):
    """The record was written by a newer armcap; it is left untouched."""

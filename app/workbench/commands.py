"""Undoable operator edits (QUndoCommand), GUIDE "Edits are commands".

Every edit of labels or calibration points is a command holding the old and
the new values, so undo and redo restore the data exactly.  The command does
the change; asking the user (which marker, which range, a confirmation) is
the widget's job and happens *before* the command is built - so commands run
headless in tests.  A command that cannot be done (a gap fill over the
maximum length, say) raises :class:`~app.core.errors.ArmcapError` from its
constructor and is never pushed; a command that changes nothing marks itself
obsolete and leaves the stack.

Label commands edit a :class:`LabelStore` (one :class:`~app.core.ident.labels.LabelState`
and the per-sample detections per camera) and store only the rows (samples)
they change (:class:`~app.core.ident.labels.LabelPatch`), so a long trial's undo
history stays small.  Samples are indexed ``i`` (0..F-1), markers ``m``
(0-based; marker number m + 1), cameras by the store's keys (0-based).
"""
from __future__ import annotations

import numpy as np
from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoCommand

from app.core.ident import labels as L
from app.core.ident.gapfill import DEFAULT_MAX_GAP
from app.core.ident.track_types import TrackSettings

MOVE_ID = 0x4D4F      # QUndoCommand.id() of MoveMarker (drag steps with the same drag_id merge)


class LabelStore(QObject):
    """The label data the commands edit: per camera a LabelState and its detections.

    ``changed(camera)`` is emitted after every change.  A main window keeps
    one store per trial (or adapts its own state to this interface:
    ``labels(cam)``, ``set_labels(cam, state)``, ``detections(cam)``).
    """

    changed = Signal(int)

    def __init__(self, states=None, detections=None, parent=None):
        super().__init__(parent)
        self._states: dict[int, L.LabelState] = dict(enumerate(states)) if isinstance(states, (list, tuple)) \
            else dict(states or {})
        self._dets: dict[int, list] = dict(enumerate(detections)) if isinstance(detections, (list, tuple)) \
            else dict(detections or {})

    @property
    def cameras(self) -> list[int]:
        return sorted(self._states)

    def labels(self, camera: int) -> L.LabelState:
        return self._states[camera]

    def set_labels(self, camera: int, state: L.LabelState) -> None:
        self._states[camera] = state
        self.changed.emit(camera)

    def detections(self, camera: int) -> list:
        """The ``F`` per-sample ``(N_i, 2)`` detections of ``camera`` (empty arrays where none)."""
        d = self._dets.get(camera)
        if d is None:
            F = self._states[camera].n_samples
            return [np.zeros((0, 2))] * F
        return d

    def set_detections(self, camera: int, detections) -> None:
        self._dets[camera] = [np.asarray(getattr(x, "as_uv", lambda: x)(), float).reshape(-1, 2)
                              for x in detections]
        self.changed.emit(camera)


def _where(store: LabelStore, camera: int, i: int | None = None) -> str:
    cam = f"camera {camera + 1}"
    if i is None:
        return cam
    st = store.labels(camera)
    frame = int(st.track.frames[i]) if 0 <= i < st.n_samples else i
    return f"frame {frame}, {cam}"


# --------------------------------------------------------------------------- label commands
class LabelPatchCommand(QUndoCommand):
    """Base: replaces camera ``camera``'s labels by ``new_state``, remembering only the changed rows."""

    def __init__(self, store: LabelStore, camera: int, new_state: L.LabelState, text: str, parent=None):
        super().__init__(text, parent)
        self.store, self.camera = store, camera
        self.patch = L.make_patch(store.labels(camera), new_state)

    @property
    def is_noop(self) -> bool:
        return self.patch.empty

    def redo(self) -> None:
        if self.is_noop:
            self.setObsolete(True)
            return
        self.store.set_labels(self.camera, L.apply_patch(self.store.labels(self.camera), self.patch, True))

    def undo(self) -> None:
        if not self.is_noop:
            self.store.set_labels(self.camera, L.apply_patch(self.store.labels(self.camera), self.patch, False))


class LabelMarker(LabelPatchCommand):
    """Give the blob at ``uv`` marker number ``marker + 1`` at sample ``i``."""

    def __init__(self, store, camera, i, marker, uv, det_index=-1, parent=None):
        new = L.place_marker(store.labels(camera), i, marker, uv, det_index)
        super().__init__(store, camera, new, f"Label marker {L.marker_label(marker)} at {_where(store, camera, i)}",
                         parent)


class MoveMarker(LabelPatchCommand):
    """Move marker ``marker`` at sample ``i`` to ``uv`` (one finished drag = one command).

    Push one per finished drag.  For a live drag that pushes every step,
    give the steps the same ``drag_id``: they merge into one undo step.
    """

    def __init__(self, store, camera, i, marker, uv, det_index=-1, drag_id=None, parent=None):
        new = L.move_marker(store.labels(camera), i, marker, uv, det_index)
        self.key = (camera, i, marker)
        self.drag_id = drag_id
        u, v = (float(x) for x in np.asarray(uv, float).reshape(2))
        super().__init__(store, camera, new,
                         f"Move marker {L.marker_label(marker)} to ({u:.1f}, {v:.1f}) at {_where(store, camera, i)}",
                         parent)

    def id(self) -> int:
        return MOVE_ID if self.drag_id is not None else -1

    def mergeWith(self, other) -> bool:
        if not isinstance(other, MoveMarker) or other.drag_id != self.drag_id or other.key != self.key:
            return False
        self.patch = L.compose_patches(self.patch, other.patch)
        self.setText(other.text())
        return True


class DeleteMarker(LabelPatchCommand):
    def __init__(self, store, camera, i, marker, parent=None):
        new = L.delete_marker(store.labels(camera), i, marker)
        super().__init__(store, camera, new, f"Delete marker {L.marker_label(marker)} at {_where(store, camera, i)}",
                         parent)


class SwapLabels(LabelPatchCommand):
    def __init__(self, store, camera, i, a, b, parent=None):
        new = L.swap_labels(store.labels(camera), i, a, b)
        super().__init__(store, camera, new, f"Swap markers {a + 1} and {b + 1} at {_where(store, camera, i)}",
                         parent)


class HideMarker(LabelPatchCommand):
    def __init__(self, store, camera, i, marker, hidden=True, parent=None):
        new = L.hide_marker(store.labels(camera), i, marker, hidden)
        verb = "Hide" if hidden else "Unhide"
        super().__init__(store, camera, new, f"{verb} marker {L.marker_label(marker)} at {_where(store, camera, i)}",
                         parent)


class Retrack(LabelPatchCommand):
    """Re-track forward (+1) or backward (-1) from sample ``i`` - one undo step."""

    def __init__(self, store, camera, i, direction=+1, settings: TrackSettings | None = None, parent=None):
        new = L.retrack_labels(store.labels(camera), store.detections(camera), i, direction, settings)
        way = "forward" if direction > 0 else "backward"
        super().__init__(store, camera, new, f"Re-track {way} from {_where(store, camera, i)}", parent)


class FillGap(LabelPatchCommand):
    """Interpolate marker ``marker``'s gaps in samples ``start..stop-1``; refused (raises) beyond ``max_gap``."""

    def __init__(self, store, camera, marker, start, stop, method="linear", max_gap=DEFAULT_MAX_GAP, parent=None):
        new = L.fill_gap(store.labels(camera), marker, start, stop, method, max_gap)
        st = store.labels(camera)
        f0, f1 = int(st.track.frames[max(0, start)]), int(st.track.frames[min(st.n_samples, stop) - 1])
        super().__init__(store, camera, new,
                         f"Fill gap ({method}) of marker {L.marker_label(marker)}, frames {f0}-{f1}, "
                         f"{_where(store, camera)}", parent)


# --------------------------------------------------------------------------- calibration points
class ChangeCalibrationPoint(QUndoCommand):
    """Change one field of one control point (a typed cell, an assigned marker).

    ``model`` has ``point_value(row, field)`` and ``set_point_value(row, field,
    value)`` (e.g. the wizard's control-point table); values are whatever the
    model stores for that field (cell text, a detection index ...).
    """

    def __init__(self, model, row: int, field: str, value, text: str | None = None, parent=None):
        self.model, self.row, self.field = model, row, field
        self.old = model.point_value(row, field)
        self.new = value
        super().__init__(text or f"Set {field} of control point {row + 1} to {value!r}", parent)

    def redo(self) -> None:
        if self.old == self.new:
            self.setObsolete(True)
            return
        self.model.set_point_value(self.row, self.field, self.new)

    def undo(self) -> None:
        self.model.set_point_value(self.row, self.field, self.old)


class SetTrialCalibration(QUndoCommand):
    """Camera ``camera``'s calibration of a trial becomes the file ``path`` (as the project stores it);
    the trial's state ("calibrated") follows.  ``on_change(entry, camera)`` after each redo / undo."""

    def __init__(self, project, entry, camera: int, path: str, on_change=None, parent=None):
        from app.core.errors import ArmcapError
        self.project, self.entry, self.camera = project, entry, int(camera)
        self.old = list(entry.calibrations)
        if not 0 <= self.camera <= len(self.old):
            raise ArmcapError(f"camera {self.camera + 1} of {entry.id}, which has {len(self.old)} calibration(s): "
                              "calibrate the cameras before it first")
        self.new = self.old[:self.camera] + [str(path)] + self.old[self.camera + 1:]
        self.on_change = on_change
        super().__init__(f"Calibration of camera {self.camera + 1} of {entry.id}: {path}", parent)

    def _set(self, cals: list) -> None:
        self.entry.calibrations = list(cals)
        self.project.refresh_state(self.entry)
        if self.on_change is not None:
            self.on_change(self.entry, self.camera)

    def redo(self) -> None:
        if self.new == self.old:
            self.setObsolete(True)
            return
        self._set(self.new)

    def undo(self) -> None:
        self._set(self.old)


__all__ = ["LabelStore", "LabelPatchCommand", "LabelMarker", "MoveMarker", "DeleteMarker", "SwapLabels",
           "HideMarker", "Retrack", "FillGap", "ChangeCalibrationPoint", "SetTrialCalibration"]

"""The automatic identification in the window's labelling mode: Identify (I) and Accept (Enter).

A mixin of :class:`app.widgets.labelling_tools.LabellingTools` (kept apart: one idea); it uses the
tools' ``session``, ``state``, ``stack``, ``overlays``, ``proposals``, ``active``, ``on``,
``_status`` and ``_update_banner``.

Identify runs the engine's automatic identification (:func:`app.workbench.auto_labels.propose`: the
same search as ``--seeds auto``) on the frame shown of both cameras, and a trial without seeds gets
it by itself when the labelling opens; the proposal is drawn over the videos (``N auto``, the unsure
markers in an orange ring).  Accept places every proposed marker but the unsure ones as one undo
step; the accepted proposals keep marking their points ``auto`` in the overlays.
"""
from __future__ import annotations

import logging

import numpy as np

from app.core.errors import ArmcapError
from app.core.ident import labels as L
from app.workbench import auto_labels as AL
from app.workbench.commands import LabelPatchCommand
from app.workbench.label_session import TrialLabels

log = logging.getLogger(__name__)


class AutoIdentifyMixin:
    """Identify and Accept (see the module docstring)."""

    @staticmethod
    def _seeds_empty(s: TrialLabels) -> bool:
        return all(not np.isfinite(s.labels(c).track.uv[:L.SEED_SAMPLES]).any() for c in s.cameras)

    def _identify_first(self, s: TrialLabels) -> None:
        """A trial without seeds: its first seed frame identified when the labelling opens."""
        if self.session is not s or not self.on or 0 not in s.cameras or not s.labels(0).n_samples:
            return
        f = self.state.trial.timeline.common_frame(0, int(s.labels(0).track.frames[0]))
        self.identify(f, quiet=True)

    def identify(self, frame: int | None = None, quiet: bool = False) -> AL.Proposal | None:
        """Identify the markers of camera-1 frame ``frame`` (the frame shown) automatically and show the
        proposal; None (and the reason in the status bar, unless ``quiet``) when it cannot be done."""
        s = self.session
        if s is None or not self.overlays:
            return None
        f = self.state.frame if frame is None else int(frame)
        try:
            p = AL.propose(s, f)
        except ArmcapError as err:
            if not quiet:
                self._status(f"Identify: {err}")
            log.info("identify %s frame %s: %s", s.trial_id, f, err)
            return None
        self.proposals[s.trial_id] = p
        self._show_proposal(s)
        log.info("identify %s frame %s: %s (%s)", s.trial_id, f, p.summary(), "; ".join(p.notes))
        if not quiet:
            self._status(p.summary(), 15000)
        self._update_banner()
        return p

    def _show_proposal(self, s: TrialLabels) -> None:
        p = self.proposals.get(s.trial_id)
        for c, ov in self.overlays.items():
            ov.auto_mask = lambda c=c, s=s: self._auto_mask(s, c)
            ov.set_proposal(p)

    def _auto_mask(self, s: TrialLabels, camera: int):
        st = s.labels(camera)
        mask = np.zeros(st.track.status.shape, bool)
        for p in list(s.accepted_proposals) + [self.proposals.get(s.trial_id)]:
            if p is not None:
                mask |= AL.auto_points(st, p, camera)
        return mask

    def accept(self) -> bool:
        """Enter: the proposal's markers (all but the unsure ones) become the labels, one undo step."""
        s = self.session
        p = self.proposals.get(s.trial_id) if s is not None else None
        if p is None:
            self._status("nothing to accept: identify the markers first (I)")
            return False
        new = {c: AL.accepted_labels(s.labels(c), p, c) for c in s.cameras}
        changed = [c for c in s.cameras if not new[c].equals(s.labels(c))]
        if not changed:
            self._status("the automatic labels are already the labels")
            return False
        frames = " and ".join(str(f) for f in p.frames1)
        self.stack.beginMacro(f"Accept the automatic labels of frame {frames}")
        for c in changed:
            self.stack.push(LabelPatchCommand(s.store, c, new[c], f"automatic labels, camera {c + 1}"))
        self.stack.endMacro()
        if p not in s.accepted_proposals:
            s.accepted_proposals.append(p)
        for ov in self.overlays.values():
            ov.refresh()
            ov.advance_guided()                     # the guided labelling asks for the unsure markers
        self._status(f"accepted the automatic labels of frame {frames}"
                     + (f"; label markers {', '.join(str(m + 1) for m in sorted(p.unsure))} (unsure)"
                        if p.unsure and L.next_to_label(s.labels(self.active)) is not None else ""))
        self._update_banner()
        return True

    def proposal_note(self) -> str:
        """What the banner adds while a proposal waits: what was found, what to do."""
        s = self.session
        p = self.proposals.get(s.trial_id) if s is not None else None
        if p is None:
            return ""
        waiting = [ov.pending() for ov in self.overlays.values()]
        if not any(a.any() or b.any() for a, b in waiting):
            return ""
        return p.summary()

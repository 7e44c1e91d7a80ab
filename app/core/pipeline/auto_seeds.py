"""``--seeds auto``: the seeds of a take found by the automatic identification
(:mod:`app.core.ident.auto`) instead of the operator's labels, for the command
line, the study commands and the window alike.

The instant identified is the first camera-1 frame every camera recorded (or the
first output frame, ``start_frame``, when later), and the one a sampling step
after it: each camera's seeds are its own frames there.  Nothing is guessed: an
identification that is not sure is refused (:class:`~app.core.ident.auto.IdentificationRefused`,
one line naming the markers), with the proposal kept on the error for the
window's guided labelling.
"""
from __future__ import annotations

from app.core.ident.auto import IdentificationRefused, first_paired_frame, identify_take

AUTO = "auto"


def is_auto(seeds) -> bool:
    return isinstance(seeds, str) and seeds.strip().lower() == AUTO


def identify_seeds(cals, videos, mset, offsets, ratios=None, every=None, detect_settings=None, template=None,
                   m_ratio: float = 1.0 / 3.0, start_frame=None):
    """Per camera (own frames (K,), uv (K, M, 2)) as the seeds CSV gives, and what ``trial.json`` keeps
    of the identification (``identification.seeds``).  ``template``: a trial folder of the same subject
    (its marker distances), a :class:`~app.core.ident.template.SubjectTemplate`, or None."""
    from app.core.ident import template as tpl

    if template is not None and not isinstance(template, tpl.SubjectTemplate):
        template = tpl.load(template, mset)
    g0 = first_paired_frame(offsets, ratios)
    if start_frame is not None:
        g0 = max(g0, int(start_frame))
    step = max(1, int(every or 1))
    res = identify_take(cals, videos, mset, offsets, [g0, g0 + step], detect_settings=detect_settings,
                        ratios=ratios, template=template, m_ratio=m_ratio)
    if not res.sure:
        raise IdentificationRefused(f"--seeds auto: {res.message()}; label them (--seeds FILE, or the window's "
                                    "labelling mode, where the proposal is filled in)", res)
    return res.seed_data(), res.to_dict()

"""The workbench's models and Qt adapters (no widgets): project, shared state,
timeline, frame loading and background jobs.  ``project``, ``trial_data``
and ``app.core.sync.timeline`` need no Qt; the rest use PySide6."""

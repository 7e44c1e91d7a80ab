"""armcap — video-based 3-D motion capture of the human arm.

``app.core`` is the measurement engine (numpy/scipy/OpenCV, never Qt);
``app.widgets`` holds the Qt views; ``app.cli`` the ``armcap`` command.
"""
__version__ = "0.1.0"

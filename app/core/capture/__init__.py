"""Capture: live cameras in, a recorded take out.

In: camera sources (OpenCV ``VideoCapture`` devices by index or path, or a video file played as a
live camera on its own clock), each delivering grey frames with the host's monotonic time stamp and
the device's own where it has one.  Out: one video file per camera (FFV1 in MKV, or MJPG in AVI),
written by a process of its own as the frames arrive, a time-stamp side file per camera, the frames the
cameras dropped (gaps in their time stamps) and the camera offset the time stamps give; and the live
checks an operator watches before and while recording (blobs against the marker set, the reference
marker against its place at calibration, a motion meter for the sync hand jerk, disk time left).
Uses detect (blobs), video (decoding a simulated camera's file, the time-stamp gap rule) and files below it.
"""

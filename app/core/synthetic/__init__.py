"""Generated scenes with a known truth: the arm, the cameras, the rendered videos.

* :mod:`.arm`, :mod:`.motions` — a kinematic arm and the tasks' joint-angle
  trajectories;
* :mod:`.cameras` — ideal pinhole cameras (the thesis geometry by default);
* :mod:`.render` — what the thesis's black-and-white cameras would record;
* :mod:`.demo`, :mod:`.demo_paths` — the demo study and where it lives;
* :mod:`.generalisation`, :mod:`.generalisation_score` — takes drawn from
  parameter ranges with a seed each, and their scoring against the truth;
* :mod:`.field`, :mod:`.interlace` — stand-ins for outdoor field footage and
  interlaced cameras.

Used by the tests, the benchmarks and the demo; never by a measurement.
"""

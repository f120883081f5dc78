"""The field's training-free classics, as VPR-Bench ships them: ``hog`` and ``cohog`` (numpy + OpenCV, no torch).

Both need the ``classics`` extra (``pip install 'placebench[classics]'``: opencv-python-headless and
scikit-image). :mod:`baselines.classics.base` holds what they share (image input, descriptor cache, ranking,
optional cone sequence matching, per-part timings); :mod:`baselines.classics.hog` and
:mod:`baselines.classics.cohog` the descriptors and their scores.
"""

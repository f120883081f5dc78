"""The Gymnasium environment: :class:`~placebench.env.core.PlaceRecognitionEnv` and its registered ids.

Submodules: ``core`` (the environment), ``render`` (``rgb_array`` frames), ``registration`` (the ids).
Importing this package stays cheap; ``placebench.env.core`` loads on first use.
"""

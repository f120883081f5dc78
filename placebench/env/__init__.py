"""The Gymnasium environment: :class:`~placebench.env.core.PlaceRecognitionEnv` and its registered ids.

Submodules: ``core`` (the environment), ``answer_view`` (the ``rgb_array`` frames of ``render()``),
``registration`` (the ids).
Importing this package stays cheap; ``placebench.env.core`` loads on first use.
"""

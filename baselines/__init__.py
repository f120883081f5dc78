"""placebench's baseline localizers and their training code.

They use placebench's public API only and are found by entry points (group ``placebench.localizers``).
"""

"""Deprecated name of :mod:`placebench.thread_pools` (renamed in issue 23: :mod:`baselines.threads` is the
torch side); importing it warns and gives :mod:`placebench.thread_pools` itself."""

from placebench.deprecation import alias_module

alias_module(__name__, "placebench.thread_pools")

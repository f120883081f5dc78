"""Deprecated name of :mod:`placebench.env.answer_view` (renamed in issue 23, apart from the synthetic route's
:mod:`placebench.synthetic.render`); importing it warns and gives :mod:`placebench.env.answer_view` itself."""

from placebench.deprecation import alias_module

alias_module(__name__, "placebench.env.answer_view")

"""Package data: the files ``placebench new-localizer`` fills in (``localizer/*.tmpl``, :mod:`string.Template`)."""

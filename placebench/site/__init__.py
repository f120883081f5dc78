"""The leaderboard as a static web site (``placebench leaderboard --html DIR``): :func:`write_site`.

:mod:`placebench.site.page` decides what the page says (the ``--format csv`` table cut into comparable
groups, row details from the reports), :mod:`placebench.site.figures` draws the per-group figures and
:mod:`placebench.site.write` renders the Jinja2 template and writes the folder.
"""

from placebench.site.write import SiteFolderError, check_site_folder, write_site

__all__ = ["SiteFolderError", "check_site_folder", "write_site"]

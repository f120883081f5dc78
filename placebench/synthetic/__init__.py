"""The built-in synthetic route: an offline, deterministic place-recognition benchmark.

A procedural world of route segments (each a Places365 scene class that decides its look) is rendered
with perspective from a camera walking a corridor between textured sides, ground and sky. A database
traverse and a query traverse walk it under different conditions (light, season, viewpoint, speed,
blur, noise, JPEG, pedestrians), the query also takes detours the database never saw, and look-alike
segments repeat along the route. Ground truth comes from the rendered positions.

Modules: :mod:`~placebench.synthetic.textures` (procedural textures per scene class),
:mod:`~placebench.synthetic.world` (segments, scene classes, route geometry, detours),
:mod:`~placebench.synthetic.render` (the vectorised corridor renderer),
:mod:`~placebench.synthetic.conditions` (illumination, seasons, pedestrians, blur, noise, JPEG),
:mod:`~placebench.synthetic.speed` (walker speed profiles), :mod:`~placebench.synthetic.presets`
(``easy``, ``hard``, ``assistive`` as data) and :mod:`~placebench.synthetic.route` (:func:`synthetic`).
"""

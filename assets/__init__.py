"""Package data ``dip_env.assets``: the shipped MJCF files.

``dip.xml`` is ``build_mjcf(PendulumParams())``, written by
``python -m dip_env.model.mjcf > assets/dip.xml``; find it with
``dip_env.model.mjcf.asset_path("dip.xml")``.
"""

"""The application layer: the ``dip-swingup`` command and the benchmark's controller catalog.

It sits on top of both packages: :mod:`dip_env` (the model, the environment and the
benchmark harness, which runs any :class:`dip_env.protocols.Controller`) and
:mod:`controllers` (the solvers and controllers, built on :mod:`dip_env.model`).
Neither of those imports this package.

* :mod:`dip_swingup.catalog`: the benchmark's controllers by name;
* :mod:`dip_swingup.cli`: the ``dip-swingup`` command (also ``python -m dip_swingup``).
"""

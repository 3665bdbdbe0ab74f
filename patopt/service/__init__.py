"""The optimisation service: ``patopt serve``.

An interface layer over :mod:`patopt.jobs` (nothing in patopt imports it): a FastAPI app
(:mod:`.app`) with its REST API under ``/api/v1`` and a web page at ``/``, a job table in
SQLite or PostgreSQL (:mod:`.db`), worker processes that run the jobs (:mod:`.worker`)
and the server that ties them together (:mod:`.server`). Needs the ``serve`` extra:
``pip install 'patopt[serve]'``.
"""

from __future__ import annotations

from patopt.service.server import serve as _serve

__all__ = ["serve"]


def serve(**kwargs):
    """Run the service (see :func:`patopt.service.server.serve`)."""

    return _serve(**kwargs)

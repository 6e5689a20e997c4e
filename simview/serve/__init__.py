"""The HTTP service over instance memories: a JSON API for robots and a web page for people.

:func:`create_app` builds the FastAPI application from loaded homes (:mod:`.homes`); ``simview
serve`` (:mod:`simview.cli.serve`) loads them and runs it with uvicorn. docs/serve.md describes
the endpoints; docs/security.md the token and the limits.
"""

from simview.serve.app import create_app
from simview.serve.auth import load_or_create_token
from simview.serve.homes import Home, Homes, load_homes, name_homes
from simview.serve.limits import Limits

__all__ = [
    "Home",
    "Homes",
    "Limits",
    "create_app",
    "load_homes",
    "load_or_create_token",
    "name_homes",
]

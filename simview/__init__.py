"""SimView: object instance retrieval for assistive robots.

Stages (one subpackage each): ``scene`` → ``render`` → ``observe`` → ``models`` →
``memory`` → ``train`` → ``eval``; ``cli`` holds one thin command per stage.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]

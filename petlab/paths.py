"""Where things are: the package's own files, and the repository for its tooling only.

The library reads its own files through ``importlib.resources`` (they ship in the wheel):
:data:`PAPER_EXAMPLE` is the example of Section VI, ``petlab/data/paper_example.toml``
(the repository's ``data/paper_example.toml`` is a link to it).

The repository's folders (``ROOT``, ``DATA``, ``FIGURES``, ``NOTEBOOKS``: ``from petlab.paths import FIGURES``) are
for the Makefile, the notebooks and the tests, which pass them to the functions that write
products; the library never writes into a folder it guessed.  They are found from the current
folder (a petlab checkout is a folder holding ``pyproject.toml``, ``petlab/__init__.py`` and
``notebooks/``, the current folder or one above it), never from where the package is installed:
an installed petlab has no repository.  Outside a checkout, reading them raises
:class:`petlab.PetlabValueError` naming the folder to pass instead.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

# ROOT, DATA, FIGURES and NOTEBOOKS are module attributes computed on access (__getattr__ below)
__all__ = ["PAPER_EXAMPLE", "package_file", "checkout", "in_repository", "writes_allowed", "SAVE_ENV"]

#: The environment variable that, set to "0", keeps a notebook run from writing any file (the test suite sets it).
SAVE_ENV = "PETLAB_SAVE"

_REPOSITORY = {"ROOT": (), "DATA": ("data",), "FIGURES": ("figures",), "NOTEBOOKS": ("notebooks",)}


def writes_allowed() -> bool:
    """Whether a notebook run may write its products (figures, tables): unless ``PETLAB_SAVE=0`` (:data:`SAVE_ENV`).

    Returns
    -------
    bool
    """
    import os

    return os.environ.get(SAVE_ENV, "1") != "0"


def package_file(name: str) -> Path:
    """A file shipped in ``petlab/data/`` (package data), as a path.

    Parameters
    ----------
    name : str
        The file's name, e.g. ``"paper_example.toml"``.

    Returns
    -------
    pathlib.Path
    """
    return Path(str(resources.files(__package__).joinpath("data", name)))


#: The paper's example of Section VI (package data; ``petlab.load_paper_example()`` reads it).
PAPER_EXAMPLE = package_file("paper_example.toml")


def _is_checkout(folder: Path) -> bool:
    return ((folder / "pyproject.toml").is_file() and (folder / "petlab" / "__init__.py").is_file()
            and (folder / "notebooks").is_dir())


def checkout(start=None) -> Path | None:
    """The petlab checkout around ``start`` (default: the current folder), or None.

    Parameters
    ----------
    start : str or os.PathLike, optional
        A folder or file inside the checkout.

    Returns
    -------
    pathlib.Path or None
        The checkout's top folder (resolved), or None when ``start`` is not inside one.
    """
    here = Path.cwd() if start is None else Path(start)
    here = here.resolve()
    for folder in (here, *here.parents):
        if _is_checkout(folder):
            return folder
    return None


def in_repository(relative) -> Path:
    """``relative`` (a path inside the repository, e.g. ``data/atlas/atlas.csv``) in the checkout around the
    current folder; raises :class:`petlab.PetlabValueError` outside a checkout (see ``ROOT``)."""
    return __getattr__("ROOT") / relative


def __getattr__(name: str) -> Path:
    """``ROOT``, ``DATA``, ``FIGURES``, ``NOTEBOOKS``: the checkout's folders, found from the current folder."""
    if name not in _REPOSITORY:
        raise AttributeError(f"module 'petlab.paths' has no attribute {name!r}")
    root = checkout()
    if root is None:
        from ._validate import PetlabValueError

        raise PetlabValueError(
            f"petlab.paths.{name} is a folder of the petlab repository, and the current folder {str(Path.cwd())!r} "
            "is not inside a petlab checkout; pass the folder to read or write explicitly"
        )
    return root.joinpath(*_REPOSITORY[name])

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

The products (``data/`` and ``figures/``) can be made elsewhere: with the environment variable
``PETLAB_OUTPUTS`` (:data:`OUTPUTS_ENV`) set to a folder, ``DATA`` and ``FIGURES`` are that folder's
``data/`` and ``figures/``, and :func:`in_repository` and :func:`output_path` resolve ``data/…`` and
``figures/…`` there.  ``make reproduce`` uses it to re-make every product into ``build/reproduce/``
and compare it with the committed one; this module is the only place that reads the variable.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

# ROOT, DATA, FIGURES and NOTEBOOKS are module attributes computed on access (__getattr__ below)
__all__ = ["PAPER_EXAMPLE", "OUTPUTS_ENV", "package_file", "checkout", "in_repository", "output_path",
           "writes_allowed", "SAVE_ENV"]

#: The environment variable that, set to "0", keeps a notebook run from writing any file (the test suite sets it).
SAVE_ENV = "PETLAB_SAVE"

_REPOSITORY = {"ROOT": (), "DATA": ("data",), "FIGURES": ("figures",), "NOTEBOOKS": ("notebooks",)}
#: The folders of the products, which ``PETLAB_OUTPUTS`` moves.
_PRODUCT_FOLDERS = ("data", "figures")
#: The environment variable naming another folder for ``data/`` and ``figures/`` (``make reproduce``).
OUTPUTS_ENV = "PETLAB_OUTPUTS"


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


def _outputs_root() -> Path | None:
    """The folder holding ``data/`` and ``figures/``: ``$PETLAB_OUTPUTS`` when set, else the checkout (or None)."""
    moved = os.environ.get(OUTPUTS_ENV)
    return Path(moved).resolve() if moved else checkout()


def output_path(relative) -> Path | None:
    """Where the file ``relative`` of the repository is read and written by the products.

    ``data/…`` and ``figures/…`` lie under ``$PETLAB_OUTPUTS`` when it is set, anything else in the
    checkout around the current folder; None outside a checkout.

    Parameters
    ----------
    relative : str or os.PathLike
        A path inside the repository, e.g. ``data/atlas/atlas.csv``.

    Returns
    -------
    pathlib.Path or None
    """
    relative = Path(relative)
    root = _outputs_root() if relative.parts[:1] and relative.parts[0] in _PRODUCT_FOLDERS else checkout()
    return None if root is None else root / relative


def in_repository(relative) -> Path:
    """``relative`` (a path inside the repository, e.g. ``data/atlas/atlas.csv``) as :func:`output_path` resolves
    it; raises :class:`petlab.PetlabValueError` outside a checkout (see ``ROOT``)."""
    path = output_path(relative)
    return __getattr__("ROOT") / relative if path is None else path


def __getattr__(name: str) -> Path:
    """``ROOT``, ``DATA``, ``FIGURES``, ``NOTEBOOKS``: the checkout's folders, found from the current folder."""
    if name not in _REPOSITORY:
        raise AttributeError(f"module 'petlab.paths' has no attribute {name!r}")
    root = _outputs_root() if _REPOSITORY[name][:1] and _REPOSITORY[name][0] in _PRODUCT_FOLDERS else checkout()
    if root is None:
        from ._validate import PetlabValueError

        raise PetlabValueError(
            f"petlab.paths.{name} is a folder of the petlab repository, and the current folder {str(Path.cwd())!r} "
            "is not inside a petlab checkout; pass the folder to read or write explicitly"
        )
    return root.joinpath(*_REPOSITORY[name])

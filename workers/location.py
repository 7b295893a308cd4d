"""Where a store lives: a local folder (the default) or any fsspec URL (``s3://bucket/prefix``, ``gs://``,
``az://``, ``memory://``...), behind the one small path interface the store layer uses.

:func:`store_location` is the only place a store argument becomes a location: a local path stays a
:class:`pathlib.Path` (so everything local behaves exactly as before), a URL becomes a
:class:`RemotePath`, which answers the same questions (``/``, ``name``, ``parent``, ``is_file``,
``is_dir``, ``iterdir``, ``glob``, ``mkdir``, ``resolve``) through fsspec. ``str()`` of either is what
zarr and xarray open (zarr 3 turns a URL into its ``FsspecStore``).

Credentials and endpoints never come from a spec nor from the URL: they are the file system's usual
environment and configuration (for S3: ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``,
``AWS_PROFILE``, ``~/.aws/credentials`` and ``~/.aws/config``, ``AWS_ENDPOINT_URL`` for an
S3-compatible server; for any protocol fsspec's own ``~/.config/fsspec/*.json`` and
``FSSPEC_<PROTOCOL>_<OPTION>`` variables). A URL that carries a user or a password is refused.

An object store has no symbolic links and no partial objects: a PUT is atomic, so a chunk is
written whole or not at all, as on a local disk (temporary file renamed into place).
"""

from __future__ import annotations

import shutil
import urllib.parse
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: Listings are never cached: several processes write the same store, and a cached listing would hide
#: their objects (a resume must see every chunk written so far).
_FILESYSTEM_OPTIONS: dict[str, Any] = {"use_listings_cache": False}


class StoreURLError(ValueError):
    """A store URL that cannot be used (credentials in it, an unknown protocol, no bucket)."""


def is_url(store: Any) -> bool:
    """Whether a store argument names an fsspec URL rather than a local folder (``file://`` is local)."""
    if isinstance(store, RemotePath):
        return True
    text = str(store)
    return "://" in text and not text.startswith("file://")


def store_location(store: str | Path | RemotePath) -> Path | RemotePath:
    """The location of a store argument: a :class:`Path` for a local folder, a :class:`RemotePath` for a URL.

    Raises
    ------
    StoreURLError
        For a URL with credentials in it, without a bucket or of a protocol fsspec does not know.
    """
    if isinstance(store, (Path, RemotePath)):
        return store
    text = str(store)
    if text.startswith("file://"):
        return Path(urllib.parse.urlsplit(text).path)
    return RemotePath(text) if is_url(text) else Path(text)


class RemotePath:
    """A key prefix of an fsspec file system, used like a :class:`pathlib.Path` of the store layer.

    Parameters
    ----------
    url : str
        ``protocol://bucket/prefix`` (a trailing slash is dropped).
    """

    __slots__ = ("url",)

    def __init__(self, url: str):
        parts = urllib.parse.urlsplit(url)
        if not parts.scheme:
            raise StoreURLError(f"{url!r} is not a URL")
        if parts.username or parts.password:
            raise StoreURLError("a store URL must not carry credentials (user or password); they come from the "
                                "environment or the file system's configuration (docs/pipeline.md)")
        if not (parts.netloc or parts.path.strip("/")) and parts.scheme != "memory":
            raise StoreURLError(f"{url!r} names no bucket or container")
        import fsspec

        try:
            fsspec.get_filesystem_class(parts.scheme)
        except (ValueError, ImportError) as error:
            raise StoreURLError(f"store URL {url!r}: {error}") from None
        self.url = url.rstrip("/") if url.rstrip("/").split("://", 1)[1] else url

    # ----------------------------------------------------------------- the path interface
    @property
    def fs(self):
        """The fsspec file system of the URL (instances are shared per process by fsspec)."""
        import fsspec

        return fsspec.core.url_to_fs(self.url, **_FILESYSTEM_OPTIONS)[0]

    @property
    def key(self) -> str:
        """The URL without its protocol, as the file system names it."""
        return self.fs._strip_protocol(self.url)

    def __truediv__(self, other: str) -> RemotePath:
        return RemotePath(f"{self.url}/{str(other).strip('/')}")

    def __str__(self) -> str:
        return self.url

    def __repr__(self) -> str:
        return f"RemotePath({self.url!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RemotePath) and other.url == self.url

    def __hash__(self) -> int:
        return hash(self.url)

    @property
    def name(self) -> str:
        return self.url.rsplit("/", 1)[-1] if self.url.split("://", 1)[1] else ""

    @property
    def suffix(self) -> str:
        return Path(self.name).suffix

    @property
    def parent(self) -> RemotePath:
        protocol, rest = self.url.split("://", 1)
        return RemotePath(f"{protocol}://{rest.rsplit('/', 1)[0]}") if "/" in rest else self

    def is_file(self) -> bool:
        return bool(self.fs.isfile(self.key))

    def is_dir(self) -> bool:
        return bool(self.fs.isdir(self.key))

    def exists(self) -> bool:
        return bool(self.fs.exists(self.key))

    def is_symlink(self) -> bool:
        """Object stores have no links."""
        return False

    def iterdir(self) -> Iterator[RemotePath]:
        """The entries directly under this prefix (none if it holds nothing)."""
        try:
            names = self.fs.ls(self.key, detail=False)
        except FileNotFoundError:
            return iter(())
        prefix = self.key.rstrip("/") + "/"
        return iter([self / name[len(prefix):] for name in sorted(names) if name.startswith(prefix)
                     and name[len(prefix):]])

    def glob(self, pattern: str) -> Iterator[RemotePath]:
        """Entries directly under this prefix whose name matches ``pattern`` (no ``**``)."""
        import fnmatch

        return iter([p for p in self.iterdir() if fnmatch.fnmatchcase(p.name, pattern)])

    def mkdir(self, parents: bool = False, exist_ok: bool = False) -> None:
        """Nothing to do: object stores have no folders (a bucket must exist; it is not created here)."""

    def resolve(self) -> RemotePath:
        return self

    def absolute(self) -> RemotePath:
        return self

    def relative_to(self, other: RemotePath) -> str:
        if not self.url.startswith(other.url + "/"):
            raise ValueError(f"{self} is not under {other}")
        return self.url[len(other.url) + 1:]

    def walk_files(self) -> Iterator[tuple[RemotePath, int]]:
        """Every object under this prefix, with its size in bytes."""
        for key, info in sorted(self.fs.find(self.key, detail=True).items()):
            yield RemotePath(f"{self.url.split('://', 1)[0]}://{key}"), int(info.get("size") or 0)

    def read_bytes(self) -> bytes:
        return bytes(self.fs.cat_file(self.key))

    def write_bytes(self, data: bytes) -> None:
        self.fs.pipe_file(self.key, data)

    def write_text(self, text: str, encoding: str = "utf-8") -> None:
        self.write_bytes(text.encode(encoding))

    def unlink(self, missing_ok: bool = False) -> None:
        try:
            self.fs.rm_file(self.key)
        except FileNotFoundError:
            if not missing_ok:
                raise


def remove_tree(location: Path | RemotePath) -> None:
    """Delete a study's folder or every object under its prefix (nothing if it does not exist)."""
    if isinstance(location, RemotePath):
        try:
            location.fs.rm(location.key, recursive=True)
        except FileNotFoundError:
            pass
        return
    shutil.rmtree(location, ignore_errors=True)


def describe(location: Path | RemotePath) -> str:
    """The location for messages: a URL as given, a local folder as its absolute path."""
    return str(location) if isinstance(location, RemotePath) else str(Path(location).resolve())

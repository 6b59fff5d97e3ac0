"""Run state on disk without pickle: checkpoints and final agents as JSON plus arrays.

A state file (``ckpt/<system>/seed_<kkk>.npz``, ``agents/<system>/seed_<kkk>.npz``) is a zip
archive, readable by ``numpy.load``, holding ``state.json`` (the structure of the state) and one
``.npy`` member per array, written and read with ``allow_pickle=False``. In ``state.json``,
``None``, booleans, ints, floats, strings, lists and string-keyed dicts stand for themselves;
every other value is an object whose ``"$"`` says what it is:

- ``tuple``, ``set``, ``frozenset``, ``bytes``; ``dict`` (keys that are not strings, in
  order); ``ordered_dict`` (with its attributes: torch keeps a state dict's versions there);
- ``array``, ``numpy_scalar`` (a member ``.npy``), ``dtype`` (its ``descr``);
- ``generator``: a ``numpy.random.Generator`` as its bit generator's state (JSON ints; the bit
  generator is one of :data:`BIT_GENERATORS`);
- ``tensor``: a torch tensor or parameter (its values as an array, dtype, ``requires_grad``);
- ``object``: an instance of a class, as ``module:Qualname`` and its attributes; ``model``: a
  pydantic model, as its class and fields.

Reading runs no code that the file names: a class is looked up only in a module of the
package's agents (``hgrail_bench.agents.*``) or one of the modules the resumed system's own
class comes from (:func:`system_modules`), only if it is defined there, and it is rebuilt with
``cls.__new__(cls)`` and its ``__dict__`` filled (a pydantic model with ``model_construct``):
no constructor, ``__setstate__`` or other callable named by the file is called. Anything else
is refused with a one-line :class:`StateFileError`. Writing refuses what reading could not
rebuild (a lambda, an object of another package, one object held in two places), naming where
it sits in the state, so that a run fails at its first checkpoint rather than at its resume.
"""

from __future__ import annotations

import importlib
import io
import json
import sys
import zipfile
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from pydantic import BaseModel

from ..errors import UserError
from . import untrusted
from .storage import atomic_write_bytes

FORMAT = "hgrail-bench state"
VERSION = 1
SKELETON = "state.json"
#: where the package's own agent parts live; their classes may always be rebuilt
AGENTS_PACKAGE = "hgrail_bench.agents"
#: the NumPy bit generators a ``generator`` may name
BIT_GENERATORS: dict[str, type[np.random.BitGenerator]] = {
    cls.__name__: cls
    for cls in (
        np.random.PCG64,
        np.random.PCG64DXSM,
        np.random.MT19937,
        np.random.Philox,
        np.random.SFC64,
    )
}
_PLAIN = (type(None), bool, int, float, str)
#: a 0-based ZIP timestamp, so that the same state gives the same bytes
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


class StateFileError(UserError):
    """A state file that is not read (or a state that cannot be written), in one line."""


def system_modules(system_class: type) -> frozenset[str]:
    """The modules whose classes a state of ``system_class`` may hold, beside the package's
    agents: those that define the class and its bases (code the user runs already)."""
    return frozenset(cls.__module__ for cls in system_class.__mro__ if cls.__module__ != "builtins")


def _trusted(module: str, modules: frozenset[str]) -> bool:
    return module in modules or module.startswith(AGENTS_PACKAGE + ".")


def _qualified(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _torch() -> Any:
    """Torch if something imported it already (no tensor exists otherwise), else ``None``."""
    return sys.modules.get("torch")


class _Encoder:
    def __init__(self, modules: frozenset[str]) -> None:
        self.modules = modules
        self.arrays: list[np.ndarray] = []
        #: each mutable object met, by id, with where: kept alive so that no id is reused
        self.seen: dict[int, tuple[str, object]] = {}

    def _once(self, obj: object, where: str) -> None:
        first, _ = self.seen.setdefault(id(obj), (where, obj))
        if first != where:
            raise StateFileError(
                f"{where} is the same object as {first}: a state file keeps each object once "
                "(store one of them, and rebuild the other in load_state_dict)"
            )

    def _array(self, array: np.ndarray) -> str:
        if array.dtype.hasobject:
            raise TypeError("an array of Python objects")
        self.arrays.append(array)
        return f"{len(self.arrays) - 1}.npy"

    def _items(self, obj: dict[Any, Any], where: str) -> list[list[Any]]:
        return [
            [self.value(k, f"{where} key {k!r}"), self.value(v, f"{where}[{k!r}]")]
            for k, v in obj.items()
        ]

    def _attributes(self, obj: dict[str, Any], where: str) -> dict[str, Any]:
        """An object's attributes (``vars``), a JSON object of names."""
        return {name: self.value(v, f"{where}.{name}") for name, v in obj.items()}

    def value(self, obj: Any, where: str) -> Any:
        kind = type(obj)
        if kind in _PLAIN:
            return obj
        if kind is list:
            self._once(obj, where)
            return [
                v if type(v) in _PLAIN else self.value(v, f"{where}[{i}]")
                for i, v in enumerate(obj)
            ]
        if kind is dict:
            self._once(obj, where)
            if all(type(k) is str for k in obj) and "$" not in obj:
                return {k: self.value(v, f"{where}[{k!r}]") for k, v in obj.items()}
            return {"$": "dict", "items": self._items(obj, where)}
        if kind is tuple:
            items = [self.value(v, f"{where}[{i}]") for i, v in enumerate(obj)]
            return {"$": "tuple", "items": items}
        if kind in (set, frozenset):
            self._once(obj, where)
            return {"$": kind.__name__, "items": [self.value(v, f"{where} item") for v in obj]}
        if kind is bytes:
            return {"$": "bytes", "npy": self._array(np.frombuffer(obj, dtype=np.uint8))}
        if kind is OrderedDict:
            self._once(obj, where)
            node: dict[str, Any] = {"$": "ordered_dict", "items": self._items(obj, where)}
            if vars(obj):  # torch's state dicts carry their modules' versions in _metadata
                node["attributes"] = self._attributes(vars(obj), where)
            return node
        try:
            return self._special(obj, kind, where)
        except TypeError as error:
            raise StateFileError(
                f"{where}: a {kind.__module__}.{kind.__qualname__} cannot be kept in a state "
                f"file ({error}); keep plain data, arrays, tensors, generators, or objects of "
                "classes defined in the system's own module or in hgrail_bench.agents"
            ) from None

    def _special(self, obj: Any, kind: type, where: str) -> dict[str, Any]:
        if kind is np.ndarray:
            self._once(obj, where)
            return {"$": "array", "npy": self._array(obj)}
        if isinstance(obj, np.generic) and kind.__module__ == "numpy":
            return {"$": "numpy_scalar", "npy": self._array(np.asarray(obj))}
        if isinstance(obj, np.dtype):
            descr = np.lib.format.dtype_to_descr(obj)
            return {"$": "dtype", "descr": self.value(descr, f"{where}.descr")}
        if kind is np.random.Generator:
            self._once(obj, where)
            state = obj.bit_generator.state
            if state["bit_generator"] not in BIT_GENERATORS:
                raise TypeError(f"its bit generator {state['bit_generator']} is not one of ours")
            return {"$": "generator", "state": self.value(state, f"{where}.bit_generator")}
        torch = _torch()
        if torch is not None and kind in (torch.Tensor, torch.nn.Parameter):
            self._once(obj, where)
            tensor = obj.detach().cpu()
            return {
                "$": "tensor",
                "npy": self._array(tensor.numpy()),
                "dtype": str(tensor.dtype).removeprefix("torch."),
                "requires_grad": bool(obj.requires_grad),
                "parameter": kind is torch.nn.Parameter,
            }
        if not _trusted(kind.__module__, self.modules):
            raise TypeError("its class is neither the system's nor hgrail_bench's")
        self._once(obj, where)
        if isinstance(obj, BaseModel):
            if obj.__pydantic_private__ or obj.__pydantic_extra__:
                raise TypeError("a pydantic model with private or extra attributes")
            return {
                "$": "model",
                "class": _qualified(kind),
                "fields": self._attributes(obj.__dict__, where),
                "fields_set": sorted(obj.model_fields_set),
            }
        if not hasattr(obj, "__dict__"):
            raise TypeError("an object without __dict__")
        return {
            "$": "object",
            "class": _qualified(kind),
            "vars": self._attributes(vars(obj), where),
        }


def state_bytes(state: Any, modules: frozenset[str] = frozenset()) -> bytes:
    """``state`` as the bytes of a state file.

    :param state: what to keep (dicts, lists, arrays, tensors, generators, objects...).
    :param modules: modules whose classes may be kept, beside ``hgrail_bench.agents.*``.
    :raises StateFileError: naming where in ``state`` a value that cannot be kept sits.
    """
    encoder = _Encoder(modules)
    skeleton = {"format": FORMAT, "version": VERSION, "state": encoder.value(state, "state")}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        archive.writestr(_member(SKELETON), json.dumps(skeleton, separators=(",", ":")))
        for index, array in enumerate(encoder.arrays):
            with archive.open(_member(f"{index}.npy"), "w", force_zip64=True) as handle:
                np.lib.format.write_array(handle, array, allow_pickle=False)
    return buffer.getvalue()


def _member(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.external_attr = 0o644 << 16
    return info


def save_state(path: Path, state: Any, modules: frozenset[str] = frozenset()) -> None:
    """Write ``state`` to ``path`` atomically (see :func:`state_bytes`)."""
    atomic_write_bytes(path, state_bytes(state, modules))


class _Decoder:
    def __init__(self, archive: zipfile.ZipFile, modules: frozenset[str]) -> None:
        self.archive = archive
        self.modules = modules
        #: the members read: each once, so that the archive's size bounds what is allocated
        self.read: set[str] = set()
        self.kinds: dict[str, Callable[[dict[str, Any]], Any]] = {
            "dict": lambda node: dict(self.pairs(node["items"])),
            "tuple": lambda node: tuple(self.values(node["items"])),
            "set": lambda node: set(self.values(node["items"])),
            "frozenset": lambda node: frozenset(self.values(node["items"])),
            "bytes": self.raw_bytes,
            "ordered_dict": self.ordered_dict,
            "array": lambda node: self.array(node["npy"]),
            "numpy_scalar": lambda node: self.array(node["npy"])[()],
            "dtype": lambda node: np.lib.format.descr_to_dtype(self.value(node["descr"])),
            "generator": self.generator,
            "tensor": self.tensor,
            "object": self.object,
            "model": self.model,
        }

    def values(self, nodes: Any) -> list[Any]:
        if type(nodes) is not list:
            raise ValueError("a list of items expected")
        return [self.value(node) for node in nodes]

    def pairs(self, nodes: Any) -> list[tuple[Any, Any]]:
        return [(self.value(k), self.value(v)) for k, v in self.list_of_pairs(nodes)]

    @staticmethod
    def list_of_pairs(nodes: Any) -> list[list[Any]]:
        if type(nodes) is not list or any(type(n) is not list or len(n) != 2 for n in nodes):
            raise ValueError("a list of [key, value] pairs expected")
        return nodes

    def value(self, node: Any) -> Any:
        kind = type(node)
        if kind in _PLAIN:
            return node
        if kind is list:
            return [v if type(v) in _PLAIN else self.value(v) for v in node]
        if kind is not dict:
            raise ValueError(f"unexpected JSON {kind.__name__}")
        if "$" not in node:
            return {k: self.value(v) for k, v in node.items()}
        decode = self.kinds.get(node["$"]) if type(node["$"]) is str else None
        if decode is None:
            raise ValueError(f"unknown kind {node['$']!r}")
        return decode(node)

    def array(self, name: Any) -> np.ndarray:
        if type(name) is not str or not name.endswith(".npy") or name == SKELETON:
            raise ValueError(f"bad array member {name!r}")
        if name in self.read:
            raise ValueError(f"array member {name!r} is named twice (written once each)")
        self.read.add(name)
        info = self.archive.getinfo(name)  # KeyError when missing
        with self.archive.open(info) as handle:
            untrusted.check_npy(handle, info.file_size)  # before anything is allocated
            handle.seek(0)
            return np.lib.format.read_array(handle, allow_pickle=False)

    def raw_bytes(self, node: dict[str, Any]) -> bytes:
        array = self.array(node["npy"])
        if array.dtype != np.uint8 or array.ndim != 1:
            raise ValueError("bytes stored as other than a uint8 vector")
        return array.tobytes()

    def ordered_dict(self, node: dict[str, Any]) -> OrderedDict[Any, Any]:
        result: OrderedDict[Any, Any] = OrderedDict(self.pairs(node["items"]))
        vars(result).update(self.attributes(node.get("attributes", {})))
        return result

    def attributes(self, node: Any) -> dict[str, Any]:
        attributes = self.value(node)
        if type(attributes) is not dict or not all(type(k) is str for k in attributes):
            raise ValueError("attributes must be a mapping of names")
        return attributes

    def generator(self, node: dict[str, Any]) -> np.random.Generator:
        state = self.value(node["state"])
        bit_generator = (
            # a missing name (None) finds no generator, as an unknown one does
            BIT_GENERATORS.get(state.get("bit_generator"))  # type: ignore[arg-type]
            if type(state) is dict
            else None
        )
        if bit_generator is None:
            raise ValueError("a generator of an unknown bit generator")
        bits = bit_generator()
        bits.state = state
        return np.random.Generator(bits)

    def tensor(self, node: dict[str, Any]) -> Any:
        import torch  # only a state that holds tensors needs it

        array = self.array(node["npy"])
        dtype = getattr(torch, str(node["dtype"]), None)
        if not isinstance(dtype, torch.dtype):
            raise ValueError(f"unknown tensor dtype {node['dtype']!r}")
        tensor = torch.from_numpy(array if array.flags.writeable else array.copy())
        if tensor.dtype != dtype:
            raise ValueError(f"tensor values of {tensor.dtype}, not {dtype}")
        requires_grad = node["requires_grad"] is True
        if node["parameter"] is True:
            return torch.nn.Parameter(tensor, requires_grad=requires_grad)
        return tensor.requires_grad_(requires_grad)

    def cls(self, spec: Any) -> type:
        """The class ``module:Qualname`` names, if it may be rebuilt; imports nothing but the
        package's own agent modules."""
        module_name, _, qualname = str(spec).partition(":")
        if not _trusted(module_name, self.modules):
            raise ValueError(
                f"class {spec!r} is neither the system's nor hgrail_bench's (no other is rebuilt)"
            )
        module = sys.modules.get(module_name)
        if module is None and module_name.startswith(AGENTS_PACKAGE + "."):
            parts = module_name.split(".")
            if len(parts) == 3 and parts[2].isidentifier():
                module = importlib.import_module(module_name)
        found: Any = module
        for part in qualname.split("."):
            if found is None or not part.isidentifier():
                break
            found = vars(found).get(part)  # the namespace itself: no attribute hook runs
        if not (
            isinstance(found, type)
            and found.__module__ == module_name
            and found.__qualname__ == qualname
        ):
            raise ValueError(f"no class {spec!r}")
        return found

    def object(self, node: dict[str, Any]) -> Any:
        cls = self.cls(node["class"])
        if issubclass(cls, BaseModel):
            raise ValueError(f"class {node['class']!r} is a pydantic model, not a plain class")
        obj = cls.__new__(cls)
        vars(obj).update(self.attributes(node["vars"]))
        return obj

    def model(self, node: dict[str, Any]) -> BaseModel:
        cls = self.cls(node["class"])
        if not issubclass(cls, BaseModel):
            raise ValueError(f"class {node['class']!r} is not a pydantic model")
        fields = self.attributes(node["fields"])
        return cls.model_construct(set(map(str, node["fields_set"])), **fields)


def _reason(error: BaseException) -> str:
    if isinstance(error, KeyError):
        return f"missing {error}"
    return str(error) or type(error).__name__


def load_state(path: Path, modules: frozenset[str] = frozenset(), part: str | None = None) -> Any:
    """The state in the state file ``path`` (or only its top-level entry ``part``).

    :param path: a file written by :func:`save_state`.
    :param modules: modules whose classes may be rebuilt, beside ``hgrail_bench.agents.*``
        (:func:`system_modules` of the system being resumed).
    :param part: a key of the top-level mapping: only that entry is read (and returned).
    :raises StateFileError: for a missing file, a pickle, anything not written by
        :func:`save_state` or naming a class it may not rebuild; nothing in it runs.
    """
    try:
        handle = untrusted.open_regular(path, follow=True)  # not a FIFO or a device
    except untrusted.UntrustedFileError as error:
        if error.reason == "no such file":
            raise StateFileError(f"{path} is missing") from None
        raise StateFileError(f"{path} is not readable ({error.reason})") from None
    try:
        with handle:
            return _read(handle, str(path), modules, part)
    except OSError as error:
        raise StateFileError(f"{path} is not readable ({_reason(error)})") from None


def state_from_bytes(
    data: bytes, modules: frozenset[str] = frozenset(), name: str = "state"
) -> Any:
    """:func:`load_state` of bytes that :func:`state_bytes` made (``name`` is for messages)."""
    return _read(io.BytesIO(data), name, modules, None)


def _skeleton(data: bytes, name: str) -> Any:
    """``state.json``, its nesting bounded before it is parsed."""
    try:
        return untrusted.loads(data, SKELETON, untrusted.MAX_STATE_DEPTH)
    except untrusted.UntrustedFileError as error:
        raise ValueError(f"{SKELETON}: {error.reason}") from None


def _read(handle: BinaryIO, name: str, modules: frozenset[str], part: str | None) -> Any:
    try:
        if handle.read(1) == b"\x80":
            raise StateFileError(
                f"{name} is a pickle, which is never opened (unpickling a file can run any "
                "code): state files of this version are zip archives of JSON and arrays"
            )
        if not zipfile.is_zipfile(handle):
            raise StateFileError(f"{name} is not a state file (a zip archive of JSON and arrays)")
        handle.seek(0)
        with zipfile.ZipFile(handle) as archive:
            untrusted.check_zip_members(archive)  # sizes and ratios, before any member is read
            if archive.getinfo(SKELETON).file_size > untrusted.MAX_STATE_JSON_BYTES:
                raise ValueError(f"{SKELETON} is over the cap of {untrusted.MAX_STATE_JSON_BYTES}")
            skeleton = _skeleton(archive.read(SKELETON), name)
            if type(skeleton) is not dict or skeleton.get("format") != FORMAT:
                raise ValueError(f"no {FORMAT!r} in {SKELETON}")
            if skeleton.get("version") != VERSION:
                raise ValueError(f"version {skeleton.get('version')!r}, this code reads {VERSION}")
            node = skeleton["state"]
            if part is not None:
                if type(node) is not dict or part not in node:
                    raise ValueError(f"no {part!r} in the state")
                node = node[part]
            return _Decoder(archive, modules).value(node)
    except RecursionError:
        raise StateFileError(f"{name} is not a readable state file (nested too deeply)") from None
    except MemoryError:
        raise StateFileError(f"{name} is not a readable state file (too large)") from None
    except (
        ImportError,
        zipfile.BadZipFile,
        UnicodeDecodeError,
        ValueError,
        KeyError,
        TypeError,
        AttributeError,
        RuntimeError,
        OverflowError,
    ) as error:
        raise StateFileError(f"{name} is not a readable state file ({_reason(error)})") from None

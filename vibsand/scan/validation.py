"""How a scene table is validated: the :class:`Table` base of every table of :mod:`vibsand.scan.schema`
(unknown keys refused, the keys kept in file order, a check between keys once every key is valid) and
:func:`validate`, which runs a table's model on a parsed table and turns pydantic's first failure into one
InputError naming the dotted field (``parameters.grid.gamma[2]``), the value and what is allowed.
"""
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, PrivateAttr, ValidationError, model_validator

from vibsand.errors import InputError
from vibsand.scan.fieldtypes import HERE
from vibsand.scan.values import _show, check_keys

__all__ = ["Table", "validate"]


class Table(BaseModel):
    """A TOML table: unknown keys are errors; `given(key)` tells a key written from a default."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    unknown: ClassVar[str] = "unknown key; allowed: "
    _keys: tuple = PrivateAttr(default=())

    @model_validator(mode="wrap")
    @classmethod
    def _table(cls, data, handler):
        if isinstance(data, Table):
            return data
        cls._check_keys(data)
        m = handler(data)
        m._keys = tuple(data)
        m.check()
        return m

    @classmethod
    def _check_keys(cls, data) -> None:
        check_keys(HERE, data, tuple(cls.model_fields), cls.unknown)

    def check(self) -> None:
        """Rules between keys of the table, once every key is valid (InputErrors at HERE...)."""

    def given(self, key: str) -> bool:
        """Whether `key` was written in the table (not only defaulted)."""
        return key in self.model_fields_set

    @property
    def keys(self) -> tuple:
        """The keys as written, in file order."""
        return self._keys


# --------------------------------------------------------------------------- validation
def _path(where: str, loc) -> str:
    s = where
    for p in loc:
        s = f"{s}[{p}]" if isinstance(p, int) else (f"{s}.{p}" if s else str(p))
    return s


def _field(model, loc):
    """The pydantic FieldInfo at `loc` below `model` (None if there is none)."""
    info = None
    for p in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or p not in model.model_fields:
            return None
        info = model.model_fields[p]
        model = info.annotation
    return info


def validate(model, data, where: str = ""):
    """`model` validated from the parsed table `data` at the dotted field `where`; the first failure
    becomes an InputError naming its field, the value and what is allowed."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        path = _path(where, err["loc"])
        cause = err.get("ctx", {}).get("error")
        if isinstance(cause, InputError):
            field = cause.field.replace(HERE, path)
            if not path:  # the top level: its keys have no table in front
                field = field.lstrip(".") or "scene"
            raise InputError(field, cause.value, cause.allowed.replace(HERE, path)) from None
        if err["type"] == "missing":
            info = _field(model, err["loc"])
            doc = info.description if info is not None else None
            raise InputError(path, None, "missing" + (f": {doc}" if doc else "")) from None
        raise InputError(path or "scene", _show(err.get("input")), err["msg"]) from None  # pragma: no cover

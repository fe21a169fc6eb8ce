"""Reading input files without tracebacks: one text reader, one TOML reader, one JSON reader, one number check.

Every file loader of the project (vehicle, station config, scenario, tyre / suspension catalogues, precisions,
recordings, sample CSVs) reads through this module, so bytes that are not UTF-8, a document nested too deeply,
an integer too large for a float, NaN or infinity, or a value outside its physical range becomes the loader's
own error with a message saying what is wrong and what to do -- never a traceback, never a silent number.

It lives in model/ because model is the bottom layer: model, sim and station may all import it (model may
import nothing of ours; drivers read no files).
"""

from __future__ import annotations

import json
import math
import re
import tomllib
import unicodedata
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from .errors import ModelError

ErrorFactory = Callable[[str], Exception]
MAX_TOML_BYTES = 16 * 1024 * 1024  # a station/vehicle/catalogue file is a few kB; refuse a runaway file
MAX_DATA_BYTES = 2 * 1024 * 1024 * 1024  # a recording / sample file (1M samples is about 100 MB of JSON)


class UserInputError(ModelError, ValueError):
    """Base of the errors for bad input: ``user_message`` says what is wrong and what to do (shown, no traceback)."""


def _raise(error: ErrorFactory, message: str) -> NoReturn:
    raise error(message) from None


def read_text(
    path: str | Path, what: str, error: ErrorFactory = UserInputError, max_bytes: int = MAX_DATA_BYTES
) -> str:
    """The file's text, decoded as UTF-8 (a leading BOM is dropped). `what` names the file for the message."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            _raise(error, f"{what} {p}: {size} bytes is far more than such a file holds; is it the right file?")
        data = p.read_bytes()
    except OSError as exc:
        _raise(error, f"cannot read {what} {p}: {exc.strerror or exc}{_os_hint(exc)}")
    except ValueError:  # a NUL byte in the path
        _raise(error, f"cannot read {what} {escape_control(str(p))}: the file name holds a NUL character")
    return decode_text(data, f"{what} {p}", error)


def _os_hint(exc: OSError) -> str:
    """What to do about a file that cannot be read ("" when there is nothing better to say than the error)."""
    if isinstance(exc, FileNotFoundError):
        return " (check the file name and the directory)"
    if isinstance(exc, IsADirectoryError):
        return " (give a file, not a directory)"
    if isinstance(exc, PermissionError):
        return " (check the file's permissions: the station must be allowed to read it)"
    return ""


def decode_text(data: bytes, source: str, error: ErrorFactory = UserInputError) -> str:
    """UTF-8 text of `data` (BOM dropped); raises `error` naming the first bad byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        _raise(error, f"{source}: not UTF-8 text (byte {exc.start}, line {line}); save the file as UTF-8")


_TOML_WHERE = re.compile(r"\s*\((at line (\d+), column (\d+)|at end of document)\)\s*$")
TOML_SYNTAX = 'TOML is key = value lines, [table] headers, text in "quotes"'


def parse_toml(text: str, source: str, error: ErrorFactory = UserInputError) -> dict[str, Any]:
    """A TOML document as a dict; raises `error` for a syntax error or a document nested too deeply.

    The message names `source`, the line and column (or the end of the file) and what to do, e.g.
    ``vehicle file v.toml, line 3, column 7: not valid TOML (expected '=' after a key ...); correct that line ...``.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        _raise(error, toml_error_message(source, str(exc)))
    except RecursionError:
        _raise(error, f"{source}: not valid TOML: arrays or tables nested too deeply; is it the right file?")
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        if "integer string conversion" in str(exc):
            _raise(error, f"{source}: not valid TOML: an integer with thousands of digits; write a plain number")
        _raise(error, f"{source}: not valid TOML: {exc}; correct the file ({TOML_SYNTAX})")


def toml_error_message(source: str, detail: str) -> str:
    """The message for tomllib's ``detail`` ("Invalid value (at line 3, column 7)") of the file `source`."""
    m = _TOML_WHERE.search(detail)
    what = detail[: m.start()] if m else detail
    what = what[:1].lower() + what[1:]
    if m is None:
        return f"{source}: not valid TOML ({what}); correct the file ({TOML_SYNTAX})"
    if m.group(2) is None:
        return f"{source}, at the end of the file: not valid TOML ({what}); the file ends inside a value or a table"
    return (
        f"{source}, line {m.group(2)}, column {m.group(3)}: not valid TOML ({what}); correct that line ({TOML_SYNTAX})"
    )


def read_toml(path: str | Path, what: str, error: ErrorFactory = UserInputError) -> dict[str, Any]:
    """Read and parse a TOML file (see read_text and parse_toml)."""
    text = read_text(path, what, error, MAX_TOML_BYTES)
    return parse_toml(text, f"{what} {path}", error)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def parse_json(text: str, source: str, error: ErrorFactory = UserInputError) -> Any:
    """A JSON document; NaN and Infinity are refused (JSON has neither), as is nesting too deep."""
    try:
        return json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        _raise(error, f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})")
    except RecursionError:
        _raise(error, f"{source}: not valid JSON: nested too deeply")
    except ValueError as exc:  # NaN / Infinity, or an integer with too many digits
        _raise(error, f"{source}: not valid JSON: {exc}")


def number(
    x: Any,
    where: str,
    error: ErrorFactory = UserInputError,
    *,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    lo_open: bool = False,
) -> float:
    """`x` as a finite float within [lo, hi] (``(lo, hi]`` with lo_open); raises `error` naming `where`.
    Booleans, strings, huge integers, NaN and infinity are refused."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        _raise(error, f"{where}: expected a number{_in(lo, hi, unit)}, got {_show(x)}")
    try:
        v = float(x)
    except OverflowError:
        _raise(error, f"{where}: {_show(x)} is too large to be a number{_in(lo, hi, unit)}")
    if not math.isfinite(v):
        _raise(error, f"{where}: expected a finite number{_in(lo, hi, unit)}, got {v}")
    if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
        u = f" {unit}" if unit else ""
        if lo is not None and hi is not None:
            _raise(error, f"{where} = {v:g}{u} is outside the plausible range {lo:g}..{hi:g}{u}")
        _raise(error, f"{where} = {v:g}{u} must be{' above' if lo_open else ''}{_in(lo, hi, unit)}")
    return v


def _in(lo: float | None, hi: float | None, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f" in {lo:g}..{hi:g}{u}"
    if lo is not None:
        return f" >= {lo:g}{u}"
    if hi is not None:
        return f" <= {hi:g}{u}"
    return ""


def _show(x: Any, limit: int = 40) -> str:
    """A short printable form of a value for a message (huge integers and long strings shortened)."""
    if isinstance(x, int) and not isinstance(x, bool) and abs(x) > 10**30:
        return f"an integer of {len(str(abs(x))) if abs(x) < 10**4000 else 'thousands of'} digits"
    s = escape_control(repr(x))
    return s if len(s) <= limit else s[: limit - 3] + "..."


def control_characters(s: str) -> list[str]:
    """The control / format characters of `s` (Unicode categories Cc, Cf, Zl, Zp), as U+XXXX names."""
    return [f"U+{ord(c):04X}" for c in s if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")]


def escape_control(s: str) -> str:
    """`s` with every control / format character shown as ``\\xNN`` / ``\\uNNNN``: safe to print or send to a
    printer (no escape sequence, no cut command, no line break inside a field)."""
    out = []
    for c in s:
        if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp"):
            o = ord(c)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}")
        else:
            out.append(c)
    return "".join(out)


def plain_text(x: Any, where: str, error: ErrorFactory = UserInputError, *, max_len: int = 80) -> str:
    """`x` as a one-line printable string (no control characters, at most max_len characters)."""
    if not isinstance(x, str):
        _raise(error, f"{where}: expected text, got {_show(x)}")
    bad = control_characters(x)
    if bad:
        _raise(error, f"{where}: contains control character(s) {', '.join(sorted(set(bad)))}; type plain text only")
    if len(x) > max_len:
        _raise(error, f"{where}: {len(x)} characters, at most {max_len}")
    return x

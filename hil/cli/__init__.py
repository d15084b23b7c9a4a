"""The ``brakehil`` command: one entry point, one module per subcommand.

Each module in :data:`SUBCOMMANDS` exports ``add_subparser(subparsers)``, which
registers its parser and sets ``func`` (called with the parsed namespace; its
return value is the exit status). The helpers here keep the subcommands alike:
:func:`add_command_parser` (help text from the module docstring, in plain words),
:func:`add_bus_options` / :func:`bus_spec` (the same ``--bus`` everywhere),
:func:`writable_dir` / :func:`writable_file` (an output checked before anything
runs) and :func:`say` (a progress line, flushed, so it shows in a pipe at once).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import re
import sys
import tempfile
from pathlib import Path
from typing import TextIO

from dbc.bus import KINDS, BusError, BusSpec, resolve
from hil.settings import ConfigError

# Module names under hil.cli, in the order ``brakehil --help`` lists them.
SUBCOMMANDS = [
    "bench",
    "codegen",
    "series",
    "sim",
    "ecu",
    "plant",
    "check",
    "faults",
    "synth",
    "law",
    "validate",
    "campaign",
]


class UsageError(Exception):
    """A command-line value that is well-formed but not acceptable; printed as a usage error."""


_ROLE = re.compile(r":[a-z]+:`~?([^`<]*?)(?:\s*<[^>]*>)?`")  # :func:`name`, :class:`~a.B`, :ref:`t <x>`


def plain_doc(doc: str | None) -> str:
    """A module docstring as plain text for ``--help``: reST markup removed, paragraphs kept.

    ``name`` -> name, :func:`f` -> f, :class:`~pkg.Cls` -> Cls, *x* / **x** -> x;
    used with :class:`argparse.RawDescriptionHelpFormatter` so line breaks stay as written.
    """
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), doc or "")
    text = text.replace("``", "")
    text = re.sub(r"(?<![\w*])\*\*?([^*\s][^*]*?)\*\*?(?![\w*])", r"\1", text)
    return text.strip() + "\n"


def add_command_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser], name: str, *, doc: str | None, help: str
) -> argparse.ArgumentParser:
    """Register subcommand ``name``: ``help`` in the list of subcommands, ``doc`` (the module's
    docstring) as its description, in plain words."""
    return subparsers.add_parser(
        name, help=help, description=plain_doc(doc), formatter_class=argparse.RawDescriptionHelpFormatter
    )


def add_bus_options(
    p: argparse.ArgumentParser, *, default: str, in_process: bool, adapter_options: bool = True
) -> None:
    """``--bus/--interface``, ``--channel``, ``--bitrate``, ``--fd``: the same in every subcommand.

    ``in_process``: the subcommand also runs without a bus (``--bus none``);
    ``adapter_options``: it takes ``--bitrate``/``--fd`` (else a CAN adapter's settings
    come from python-can's configuration, ``--bus can``)."""
    names = [k for k in KINDS if in_process or k != "none"]
    p.add_argument(
        "--bus",
        "--interface",
        dest="bus",
        choices=names,
        default=default,
        metavar="NAME",
        help=(
            "CAN transport: any python-can interface (socketcan, pcan, kvaser, vector, gs_usb, slcan, "
            "socketcand, virtual, ...), udp (loopback multicast), can (python-can's configuration: "
            "CAN_INTERFACE/CAN_CHANNEL or ~/.canrc), auto (vcan0 if it exists, else udp)"
            + (", none (in-process, no bus)" if in_process else "")
            + f" (default: {default})"
        ),
    )
    p.add_argument(
        "--channel",
        metavar="CH",
        help="channel of the interface: vcan0/can0 (socketcan), GROUP:PORT (udp), PCAN_USBBUS1 (pcan), "
        "0 (kvaser, vector), a name (virtual); default: vcan0, a port per session, brakehil",
    )
    if not adapter_options:
        p.set_defaults(bitrate=None, fd=False)
        return
    p.add_argument(
        "--bitrate",
        type=int,
        metavar="BIT_S",
        help="bit rate for a CAN adapter, e.g. 500000 (socketcan: set with ip link instead)",
    )
    p.add_argument("--fd", action="store_true", help="open the CAN adapter in CAN FD mode")


def bus_spec(args: argparse.Namespace) -> BusSpec:
    """The bus the options name (``--bus none`` is not a bus: check for it before)."""
    try:
        return resolve(args.bus, args.channel, bitrate=args.bitrate, fd=args.fd)
    except BusError as exc:
        raise UsageError(f"--bus {args.bus}: {exc}") from None


def _unwritable(directory: Path) -> str | None:
    """Why ``directory`` cannot be created or written (None: it now exists and takes a file)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".brakehil-write-test-"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def writable_dir(path: Path, option: str) -> Path:
    """Create ``path`` (with parents) and make sure a file can be written in it: an output
    directory that cannot take the results is a usage error before anything runs."""
    if (why := _unwritable(path)) is not None:
        raise UsageError(f"{option} {path}: cannot create or write this directory ({why})")
    return path


def writable_file(path: Path, option: str) -> Path:
    """An output file: not a directory, and its directory can be created and written."""
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a directory")
    if (why := _unwritable(path.parent)) is not None:
        raise UsageError(f"{option} {path}: cannot create or write its directory {path.parent} ({why})")
    return path


def write_json(text: str, target: Path | str) -> None:
    """``--json FILE``: the JSON text into FILE, or onto stdout for ``-``."""
    if str(target) == "-":
        print(text, flush=True)
    else:
        Path(target).write_text(text + "\n")


def say(line: str, *, stream: TextIO | None = None) -> None:
    """Print one progress line and flush it (a pipe or a log gets it as it happens)."""
    print(line, file=stream or sys.stdout, flush=True)


def version() -> str:
    try:
        return importlib.metadata.version("brakehil")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="brakehil",
        description="CAN-bus brake-ECU emulator and HIL harness for an explicit NMPC stability controller.",
    )
    parser.add_argument("--version", action="version", version=f"brakehil {version()}")
    subparsers = parser.add_subparsers(title="subcommands", dest="subcommand", metavar="SUBCOMMAND")
    subparsers.required = True
    for name in SUBCOMMANDS:
        importlib.import_module(f"hil.cli.{name}").add_subparser(subparsers)
    return parser


def dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Run the parsed subcommand; a usage or configuration error exits 2 with its message."""
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        parser.exit(2, f"brakehil {args.subcommand}: error: {exc}\n")
    except ConfigError as exc:
        parser.exit(2, f"brakehil {args.subcommand}: configuration error: {exc}\n")
    except KeyboardInterrupt:
        parser.exit(130, "interrupted\n")


def main(argv: list[str] | None = None) -> int:
    try:  # the subcommands' modules load the shipped settings files they are built on
        parser = build_parser()
    except ConfigError as exc:
        sys.stderr.write(f"brakehil: configuration error: {exc}\n")
        return 2
    return dispatch(parser, parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

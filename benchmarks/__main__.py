"""Benchmarks: ``python -m benchmarks [SECTION ...] [--quick] [--out PATH] [--list]``.

Without a section name it runs the default sections of :mod:`benchmarks.registry` (what
``make bench`` runs), each writing its JSON file (``results/benchmark*.json``); with names,
those sections. ``--quick`` runs tiny sizes in seconds (for the test suite; timings mean
nothing) and writes nothing unless ``--out`` is given; ``--out`` needs a single section. One
named section takes its own options after its name (``python -m benchmarks execution --study``;
``python -m benchmarks SECTION --help`` lists them). ``--longrange`` is the old spelling of
the section name ``longrange``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from benchmarks import core, registry
from benchmarks.registry import Section


def _parser() -> argparse.ArgumentParser:
    """The options of every run; section names and a section's own options are the rest."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks", usage="%(prog)s [SECTION ...] [--quick] [--out PATH] [--list] [SECTION OPTIONS]",
                                 description="Run the benchmark sections (all default ones, or those named).", epilog=f"sections: {', '.join(registry.names())}", add_help=False,
                                 allow_abbrev=False)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds; timings meaningless); writes nothing unless --out")
    ap.add_argument("--out", default=None, metavar="PATH", help="JSON output of a single section (default: the section's file; --quick: none)")
    ap.add_argument("--list", action="store_true", help="list the sections and exit")
    ap.add_argument("--longrange", action="store_true", help="the section longrange (old spelling)")
    ap.add_argument("-h", "--help", action="store_true", help="this help, or a named section's options")
    return ap


def _split(rest: list[str]) -> tuple[list[str], list[str]]:
    """(section names, the section's own options): the names lead, the first option ends them."""
    k = next((i for i, a in enumerate(rest) if a.startswith("-")), len(rest))
    return rest[:k], rest[k:]


def _section_options(section: Section, module: Any, argv: list[str], show_help: bool) -> dict[str, Any]:
    """The options of its own that ``argv`` gives one section, as keywords of its ``run`` (only
    those given: the defaults are ``run``'s; a parse error exits, as argparse does)."""
    ap = argparse.ArgumentParser(prog=f"python -m benchmarks {section.name}", description=section.summary,
                                 argument_default=argparse.SUPPRESS)
    if hasattr(module, "add_options"):
        module.add_options(ap)
    return vars(ap.parse_args([*argv, *(["--help"] if show_help else [])]))


def _list() -> int:
    """Every section: what it measures, where it writes, whether this checkout has it."""
    for s in registry.SECTIONS:
        where = s.out + (f" ['{s.key}']" if s.key else "")
        flags = ("" if s.default else ", not default") + ("" if s.quick else ", no --quick")
        try:
            present = "" if registry.load(s) is not None else " (module missing in this checkout)"
        except ImportError as exc:  # a listing says what fails instead of stopping at it
            present = f" (its module fails to import: {exc})"
        print(f"{s.name:<10s} {s.summary}\n{'':10s} -> {where}{flags}{present}")
    return 0


def run_section(section: Section, quick: bool, out: str | None, options: dict[str, Any]) -> bool:
    """Run one section, print its report and write its file; False when its module is missing."""
    module = registry.load(section)
    if module is None:
        core.log(f"section {section.name}: {section.module} is not in this checkout; skipped")
        return False
    core.log(f"== section {section.name}")
    data = module.run(quick=quick, **options)
    if hasattr(module, "format_report"):
        data["report"] = module.format_report(data)
        print()
        print(data["report"], end="")
    path = out if out is not None else (None if quick else section.out)
    if path is not None:
        core.write_result(path, data, key=section.key, keep=registry.shared_keys(section))
        core.log(f"wrote {path}" + (f" ['{section.key}']" if section.key else ""))
    return True


def _sections(ap: argparse.ArgumentParser, args: argparse.Namespace, named: list[str], options: list[str]) -> list[Section]:
    """The sections to run, or an argparse error (exit 2) saying what does not fit."""
    try:
        sections = [registry.get(n) for n in named] if named else registry.default_sections(args.quick)
    except ValueError as exc:
        ap.error(str(exc))
    if (options or args.help) and len(named) != 1:
        ap.error(f"{' '.join(options) or '--help'}: a section's own options need exactly one named section")
    if args.out is not None and len(sections) != 1:
        ap.error("--out needs exactly one section")
    if args.quick and any(not s.quick for s in sections):
        ap.error(f"no --quick mode: {', '.join(s.name for s in sections if not s.quick)}")
    return sections


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    ap = _parser()
    args, rest = ap.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    if args.list:
        return _list()
    named, own = _split(rest)
    named += ["longrange"] if args.longrange else []
    if args.help and not named:
        ap.print_help()
        return 0
    sections = _sections(ap, args, named, own)
    options: dict[str, Any] = {}
    if len(named) == 1:
        module = registry.load(sections[0])
        if module is None and (own or args.help):
            ap.error(f"section {sections[0].name}: {sections[0].module} is not in this checkout")
        if module is not None:
            options = _section_options(sections[0], module, own, args.help)
    if not named and args.quick:
        for s in registry.SECTIONS:
            if s.default and not s.quick:
                core.log(f"section {s.name}: no quick mode; skipped")
    for s in sections:
        run_section(s, args.quick, args.out, options)
    return 0


if __name__ == "__main__":
    sys.exit(main())

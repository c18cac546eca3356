"""``avis effects``: the effect catalog with each parameter's unit, bounds and off value."""

from __future__ import annotations

import argparse
import json

NAME = "effects"
HELP = "list the effect catalog: parameters with units, bounds and off values (docs/effects.md)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("effect", nargs="?", default=None,
                        help="one effect id: show its explanation too")
    parser.add_argument("--json", action="store_true", help="print the catalog as JSON")


def catalog(effect_id: str | None = None) -> list[dict]:
    """The catalog (or one effect) as plain data."""
    from avis.physics.effects import available_effects, get_effect

    effects = [get_effect(effect_id)] if effect_id else list(available_effects().values())
    return [{"id": e.id, "title": e.title, "stage": e.stage, "explanation": e.explanation,
             "amplitude_dependent": e.amplitude_dependent, "time_domain": e.time_domain,
             "parameters": [{"name": p.name, "unit": p.unit, "off": p.default,
                             "bounds": list(p.bounds), "typical": p.typical, "fitted": p.fitted,
                             "description": p.description} for p in e.parameters],
             "options": [{"name": o.name, "default": o.default,
                          "choices": None if o.choices is None else list(o.choices),
                          "description": o.description} for o in e.options]}
            for e in effects]


def run(args: argparse.Namespace) -> int:
    entries = catalog(args.effect)
    if args.json:
        print(json.dumps(entries, indent=2))
        return 0
    for e in entries:
        print(f"{e['id']}: {e['title']}" + (" (amplitude dependent)" if e["amplitude_dependent"] else ""))
        if args.effect:
            print(f"  {e['explanation']}")
            print(f"  time domain: {e['time_domain']}")
        for p in e["parameters"]:
            typical = "" if p["typical"] is None else f", typical {p['typical']:g}"
            fitted = "" if p["fitted"] else ", not fitted"
            print(f"  {p['name']:<12} [{p['unit']}] off {p['off']:g}, bounds "
                  f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]{typical}{fitted}: {p['description']}")
        for o in e["options"]:
            choices = "" if o["choices"] is None else f" (one of {', '.join(o['choices'])})"
            print(f"  {o['name']:<12} option, default {o['default']!r}{choices}: {o['description']}")
    if not args.effect:
        print("add one to a table: an [[effect]] entry with id and parameters "
              "(docs/effects.md); avis effects ID explains one")
    return 0

"""Expected results copied from the paper (section IV-B), shared by the tests that check them."""

DEMO1_PLAN = [
    "gofromto idle loc1 ladle loc1",
    "grip ladle loc1",
    "move ladle loc1 pot loc1",
    "do_liquid ladle loc1 pot loc1",
    "move ladle loc1 bowl loc1",
    "cease_liquid ladle loc1 bowl loc1",
    "ungrip ladle",
]
"""Demonstration 1's plan as the paper prints it."""


def texts(steps) -> list[str]:
    """Typed plan steps as the paper prints them, to compare with the lists above."""
    return [str(step) for step in steps]

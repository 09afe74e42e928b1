"""The bale log: what a finished press turns into (for logs and plots, not for the reward)."""

from __future__ import annotations

from dataclasses import dataclass

from envs.params import CONTAINERS


@dataclass
class Bale:
    """One bale: container letter (A-E), units, quality as an integer percent."""

    material: str
    size: int
    quality_percent: int


def add_press_output(
    log: dict[str, list[Bale]], material: int, amount: int, quality: float, bale_size: int
) -> list[Bale]:
    """Append the bales of a finished press to `log` and return the bales it created.

    `amount // bale_size` full bales; a remainder above half a bale is a bale of its own,
    a smaller one joins the material's last bale (or becomes one if there is none yet).
    """
    letter = CONTAINERS[material]
    bales = log.setdefault(letter, [])
    percent = int(round(quality * 100))
    created = [Bale(letter, bale_size, percent) for _ in range(amount // bale_size)]
    bales.extend(created)
    remainder = amount % bale_size
    if remainder > bale_size // 2 or (remainder and not bales):
        bale = Bale(letter, remainder, percent)
        bales.append(bale)
        created.append(bale)
    elif remainder:
        bales[-1].size += remainder
    return created

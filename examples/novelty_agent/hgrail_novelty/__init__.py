"""An outside system for hgrail-bench: count-based novelty over (lit state, goal)."""

from .agent import CountNovelty, CountNoveltyParams

__all__ = ["CountNovelty", "CountNoveltyParams"]

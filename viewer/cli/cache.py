"""``dynlight cache list|clear``: the bake cache's entries, or none of them."""

from __future__ import annotations

import time

NAME = "cache"
HELP = "list or empty the bake cache ($DYNLIGHT_CACHE_DIR, else ~/.cache/dynlight)"


def add_arguments(p) -> None:
    p.add_argument("action", choices=("list", "clear"),
                   help="list: every entry with its size and last use; clear: remove them all")


def run(args) -> int:
    from viewer import cache
    from viewer.budget import format_bytes

    folder = cache.cache_dir()
    cap = cache.cache_max_bytes()
    if args.action == "clear":
        count, size = cache.clear()
        print(f"cache: removed {count} {'entry' if count == 1 else 'entries'} ({format_bytes(size)}) from {folder}")
        return 0
    cache.sweep_stale_temps(folder)
    found = cache.entries(folder)
    for e in reversed(found):  # most recently used first
        when = time.strftime("%Y-%m-%d %H:%M", time.localtime(e.last_use))
        print(f"{when}  {format_bytes(e.size):>9}  {e.path.name}")
    total = sum(e.size for e in found)
    print(f"cache: {len(found)} {'entry' if len(found) == 1 else 'entries'}, {format_bytes(total)} of the "
          f"{format_bytes(cap)} cap ({cache.CACHE_MAX_ENV}) in {folder}")
    return 0

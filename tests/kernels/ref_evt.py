"""Plain-Python twins of ``payload.sources.formats._evt_kernels`` (one word at a time)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class RefResult:
    events: list[tuple[int, int, int, int]] = field(default_factory=list)
    triggers: int = 0
    others: int = 0
    unknown: int = 0
    out_of_range: int = 0
    no_time: int = 0
    bad_at: int = -1  # strict mode: index of the first bad word


def ref_evt3(words: list[int], width: int, height: int, strict: bool) -> RefResult:
    r = RefResult()
    th = tl = base = y = bx = pol = t = 0
    have_t = have_y = False
    for i, w in enumerate(words):
        typ = w >> 12
        if typ == 0x8:
            new = w & 0xFFF
            if have_t and new < th and th - new >= 4095 - 10:
                base += 1 << 24
            if new != th:
                tl = 0
            th, have_t = new, True
            t = max(t, base + (th << 12) + tl)
            continue
        if not have_t:
            r.no_time += 1
            continue
        if typ == 0x6:
            tl = w & 0xFFF
            t = max(t, base + (th << 12) + tl)
        elif typ == 0x0:
            y, have_y = w & 0x7FF, True
        elif typ == 0x2:
            x = w & 0x7FF
            if x >= width or y >= height:
                if strict:
                    r.bad_at = i
                    return r
                r.out_of_range += 1
            elif not have_y:
                r.no_time += 1
            else:
                r.events.append((t, x, y, (w >> 11) & 1))
        elif typ == 0x3:
            bx, pol = w & 0x7FF, (w >> 11) & 1
        elif typ in (0x4, 0x5):
            nbits = 12 if typ == 0x4 else 8
            xs = [bx + b for b in range(nbits) if (w >> b) & 1]
            if not have_y:
                r.no_time += 1
            else:
                if strict and any(xx >= width or y >= height for xx in xs):
                    r.bad_at = i
                    return r
                for xx in xs:
                    if xx >= width or y >= height:
                        r.out_of_range += 1
                    else:
                        r.events.append((t, xx, y, pol))
            bx += nbits
        elif typ == 0xA:
            r.triggers += 1
        elif typ in (0xE, 0x7, 0xF):
            r.others += 1
        else:
            if strict:
                r.bad_at = i
                return r
            r.unknown += 1
    return r


def ref_evt2(words: list[int], width: int, height: int, strict: bool) -> RefResult:
    r = RefResult()
    th = base = t = 0
    have_t = False
    for i, w in enumerate(words):
        typ = w >> 28
        if typ == 0x8:
            new = w & 0x0FFFFFFF
            if have_t and new < th and th - new >= (1 << 28) - 1 - 10:
                base += 1 << 34
            th, have_t = new, True
        elif typ in (0x0, 0x1):
            if not have_t:
                r.no_time += 1
                continue
            x, y = (w >> 11) & 0x7FF, w & 0x7FF
            if x >= width or y >= height:
                if strict:
                    r.bad_at = i
                    return r
                r.out_of_range += 1
            else:
                t = max(t, base + (th << 6) + ((w >> 22) & 0x3F))
                r.events.append((t, x, y, typ))
        elif typ == 0xA:
            r.triggers += 1
        elif typ in (0xE, 0xF):
            r.others += 1
        else:
            if strict:
                r.bad_at = i
                return r
            r.unknown += 1
    return r

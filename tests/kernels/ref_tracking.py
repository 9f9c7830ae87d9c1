"""Plain-Python twin of ``payload.tracking._kernels``."""

from __future__ import annotations


def count_in_boxes(x, y, boxes, counts) -> int:
    n_in = 0
    for xi, yi in zip(x.tolist(), y.tolist(), strict=True):
        cx, cy = xi + 0.5, yi + 0.5
        hit = False
        for b, (x0, y0, x1, y1) in enumerate(boxes.tolist()):
            if x0 <= cx < x1 and y0 <= cy < y1:
                counts[b] += 1
                hit = True
        n_in += hit
    return n_in


def mask_in_boxes(x, y, boxes, keep) -> int:
    n_in = 0
    for i, (xi, yi) in enumerate(zip(x.tolist(), y.tolist(), strict=True)):
        cx, cy = xi + 0.5, yi + 0.5
        keep[i] = any(x0 <= cx < x1 and y0 <= cy < y1 for x0, y0, x1, y1 in boxes.tolist())
        n_in += bool(keep[i])
    return n_in

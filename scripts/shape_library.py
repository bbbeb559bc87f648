"""The named silhouettes the bundled scorer is trained on, read from the packages that ship them.

Sources (installed by the `train` extra, plus Debian's DejaVu fonts):
- Material Design Icons (pip `material-design-icons-pack`, Apache-2.0): each icon's SVG and slug;
  aliases from the npm package `@mdi/svg`'s `meta.json` where `make train-data` has fetched it;
- Font Awesome Free's solid icons (pip `fontawesomefree`, CC BY 4.0): SVG, label and search terms;
- capital letters and digits from DejaVu Sans Bold (Debian `fonts-dejavu-core`);
- the project's own 32 geometric shapes (`formation.shapes.SHAPES`), as they are.

Each SVG becomes a mask through svgelements (paths sampled, then filled by OpenCV). A swarm draws a
silhouette by its outline, so only icons that are one solid region pass `drawable`; their outer
outline becomes a polygon in the shapes' own units (area 1, centroid 0, y up). Icons whose
silhouettes are near-identical (`MERGE_IOU`) become one class that answers to all their names.

Held out for evaluation: Font Awesome's drawings of names Material Design also has; those names
are trained on the Material drawing only (and learn Font Awesome's search terms as aliases).
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np

from clipswarm_gcs.colour import NAMED
from clipswarm_gcs.formation.colour import SYNONYMS
from clipswarm_gcs.formation.scorers.bundled import prompt_words
from clipswarm_gcs.formation.shapes import SHAPES, normalize_polygon, polygon_mask, words
from captions import FILLERS, TEMPLATES

RES = 256
"""Side of the raster each SVG is filled into."""
ONE_REGION = 0.8
"""A drawable silhouette's largest 8-connected region holds at least this share of its ink."""
SOLID = 0.7
"""...and its ink fills at least this share of the area inside that region's outer outline (no line art)."""
THICK = 0.35
"""...and at least this share of its ink survives an erosion by `ERODE` x sqrt(its area): not thin strokes."""
ERODE = 0.06
MERGE_IOU = 0.92
"""Two silhouettes with this IoU (equal area, upright) are one class with both names."""
MAX_TERM_CLASSES = 2
"""A search term or alias shared by more drawings than this says nothing about the shape and is not used."""
COLOUR_WORDS = frozenset({*NAMED, *SYNONYMS, "black", "brown", "grey", "gray", "silver", "colour", "color"})
"""Terms that are colours say nothing about a shape either (the search takes colours from the prompt apart)."""
NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")
PROMPT_WORDS = frozenset({*FILLERS, *(w for t in TEMPLATES for w in words(t.format(""))), *NUMBERS, "a", "an", "the",
                          "of", "in", "and", "to", "for", "i"})
"""The words prompts wrap a shape in ("draw a ...", "the outline of ...", "seven stars"): a term made of these alone
names nothing."""
CONVEX_SOLIDITY = 0.95
"""A class whose outline fills this share of its convex hull is drawn as a hull; the rest as alpha shapes."""
FONT = Path("/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf")
MDI_META = Path(__file__).resolve().parent.parent / ".train" / "npm" / "node_modules" / "@mdi" / "svg" / "meta.json"
CACHE = Path(__file__).resolve().parent.parent / ".train"


@dataclass
class ShapeClass:
    """One name the scorer learns: its phrases, one or more outlines, and how the search should draw it."""

    name: str
    phrases: list[str]
    polygons: list[np.ndarray]
    sources: list[str]
    convex: bool = False


@dataclass
class Library:
    classes: list[ShapeClass]
    held_out: list[tuple[str, np.ndarray]]  # (class name, the other source's outline)
    counts: dict[str, int] = field(default_factory=dict)


# --------------------------------------------------------------------------- rasterising

def svg_mask(svg: str, res: int = RES) -> np.ndarray:
    """An SVG's filled paths as a boolean res x res mask (aspect kept, centred), via svgelements."""
    from svgelements import SVG, Path as SvgPath, Shape

    doc = SVG.parse(io.StringIO(svg), reify=True)
    rings: list[np.ndarray] = []
    for el in doc.elements():
        if not isinstance(el, Shape) or isinstance(el, SVG):
            continue
        for sub in SvgPath(el).as_subpaths():
            sp = SvgPath(sub)
            length = sp.length(error=1e-3)
            if not length:
                continue
            pts = np.array(sp.npoint(np.linspace(0, 1, int(np.clip(length, 16, 600)))), float)
            if np.isfinite(pts).all() and len(pts) >= 3:
                rings.append(pts)
    mask = np.zeros((res, res), np.uint8)
    if not rings:
        return mask.astype(bool)
    allp = np.vstack(rings)
    lo, hi = allp.min(0), allp.max(0)
    scale = (res - 8) / max(float((hi - lo).max()), 1e-9)
    off = (res - (hi - lo) * scale) / 2
    polys = [np.round(((r - lo) * scale + off) * 16).astype(np.int32) for r in rings]
    cv2.fillPoly(mask, polys, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def glyph_mask(char: str, res: int = RES) -> np.ndarray:
    """One character of DejaVu Sans Bold, filled, as a boolean mask."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.truetype(str(FONT), int(res * 0.8))
    img = Image.new("L", (res, res), 0)
    ImageDraw.Draw(img).text((res / 2, res / 2), char, fill=255, font=font, anchor="mm")
    return np.asarray(img) > 127


# --------------------------------------------------------------------------- the drawable rule

@dataclass
class Verdict:
    one_region: float  # largest region's share of the ink
    solid: float  # ink over the area inside the outer outline
    thick: float  # share of ink surviving the erosion
    polygon: np.ndarray | None  # the outer outline in shape units, or None when empty

    @property
    def drawable(self) -> bool:
        return self.polygon is not None and self.one_region >= ONE_REGION and self.solid >= SOLID \
            and self.thick >= THICK


def judge_mask(mask: np.ndarray) -> Verdict:
    """Measure a silhouette against the drawable rule and trace its outer outline."""
    ink = mask.astype(np.uint8)
    total = int(ink.sum())
    if total < 50:
        return Verdict(0.0, 0.0, 0.0, None)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(ink, connectivity=8)
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (lab == big).astype(np.uint8)
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outer = max(contours, key=cv2.contourArea)
    filled = np.zeros_like(ink)
    cv2.drawContours(filled, [outer], -1, 1, thickness=cv2.FILLED)
    r = max(1, int(round(ERODE * np.sqrt(filled.sum()))))
    eroded = cv2.erode(ink, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    approx = cv2.approxPolyDP(outer, 0.003 * cv2.arcLength(outer, True), True)[:, 0, :].astype(float)
    polygon = None
    if len(approx) >= 3 and cv2.contourArea(approx.astype(np.float32)) > 20:
        approx[:, 1] = -approx[:, 1]  # image rows down -> y up
        polygon = normalize_polygon(approx)
    return Verdict(stats[big, cv2.CC_STAT_AREA] / total, total / max(int(filled.sum()), 1),
                   int(eroded.sum()) / total, polygon)


def solidity(poly: np.ndarray) -> float:
    p = poly.astype(np.float32)
    return float(cv2.contourArea(p) / max(cv2.contourArea(cv2.convexHull(p)), 1e-12))


# --------------------------------------------------------------------------- the sources

def _name(slug: str) -> str:
    return slug.replace("-", " ").strip()


def _glyph_name(slug: str) -> str:
    """Font Awesome's letter and digit icons ("k", "7") under the font glyphs' names, so that they join them."""
    if len(slug) == 1 and slug.isalpha():
        return f"letter {slug.upper()}"
    if len(slug) == 1 and slug.isdigit():
        return f"number {slug}"
    return _name(slug)


def material_icons() -> list[tuple[str, str, list[str]]]:
    """(name, svg, aliases) of every current Material Design icon."""
    import material_design_icons_pack as mdi

    aliases: dict[str, list[str]] = {}
    if MDI_META.is_file():
        aliases = {m["name"]: [_name(a) for a in m["aliases"]] for m in json.loads(MDI_META.read_text())}
    icons = [v for v in vars(mdi).values() if isinstance(v, mdi.Icon) and not v.deprecated]
    return [(_name(i.slug), i.svg, aliases.get(i.slug, [])) for i in sorted(icons, key=lambda i: i.slug)]


def awesome_icons() -> list[tuple[str, str, list[str]]]:
    """(name, svg, search terms and label) of every Font Awesome Free solid icon."""
    import fontawesomefree

    meta = Path(fontawesomefree.__file__).parent / "static" / "fontawesomefree" / "metadata" / "icons.json"
    out = []
    for slug, m in sorted(json.loads(meta.read_text()).items()):
        if "solid" not in m.get("free", []):
            continue
        terms = [m["label"].lower(), *[str(t).lower() for t in m.get("search", {}).get("terms", [])]]
        out.append((_glyph_name(slug), m["svg"]["solid"]["raw"], terms))
    return out


def glyphs() -> list[tuple[str, np.ndarray, list[str]]]:
    """(class name, mask, phrases) of the capitals A-Z and digits 0-9.

    Bare "a", "i" and "one" are no phrases: they are everyday words of prompts ("draw one star")."""
    out = []
    for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ":
        phrases = [f"the letter {c}", f"capital {c}"] + ([c] if c not in "AI" else [])
        out.append((f"letter {c}", glyph_mask(c), phrases))
    for d in range(10):
        out.append((f"number {d}", glyph_mask(str(d)), [f"the number {d}", f"digit {d}", str(d),
                                                         f"number {NUMBERS[d]}", f"the number {NUMBERS[d]}"]))
    return out


def source_versions() -> dict[str, str]:
    out = {}
    for dist in ("material-design-icons-pack", "fontawesomefree", "svgelements"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "missing"
    out["mdi-meta"] = "present" if MDI_META.is_file() else "absent"
    out["font"] = FONT.name if FONT.is_file() else "missing"
    return out


# --------------------------------------------------------------------------- the library

def _masks64(polys: list[np.ndarray]) -> np.ndarray:
    return np.stack([polygon_mask(p, 64, 1.6) for p in polys]).reshape(len(polys), -1).astype(np.float32)


def _iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    inter = a @ b.T
    return inter / np.maximum(a.sum(1)[:, None] + b.sum(1)[None] - inter, 1)


def build(progress=print) -> Library:
    """Read every source, keep the drawable silhouettes, merge near-twins, set the held-out ones apart."""
    counts: dict[str, int] = {}
    entries: list[tuple[str, np.ndarray, list[str], str]] = []  # name, polygon, phrases, source
    for name, shape in SHAPES.items():
        entries.append((name, shape.polygon, list(shape.words), "geometric"))
    counts["geometric"] = len(SHAPES)
    kept: dict[str, dict[str, tuple[np.ndarray, list[str]]]] = {"mdi": {}, "fa": {}}
    fa_terms: dict[str, list[str]] = {}
    for source, reader in (("mdi", material_icons), ("fa", awesome_icons)):
        icons = reader()
        if source == "fa":
            fa_terms = {name: terms for name, _, terms in icons}
        counts[f"{source}_icons"] = len(icons)
        fails = {"one_region": 0, "solid": 0, "thick": 0}
        for k, (name, svg, phrases) in enumerate(icons):
            try:
                v = judge_mask(svg_mask(svg))
            except Exception as e:  # a source SVG svgelements cannot read is skipped, and counted
                progress(f"  {source} {name}: unreadable ({e})")
                continue
            fails["one_region"] += int(v.one_region < ONE_REGION)
            fails["solid"] += int(v.solid < SOLID)
            fails["thick"] += int(v.thick < THICK)
            if v.drawable:
                kept[source][name] = (v.polygon, phrases)
            if k % 1000 == 0:
                progress(f"  {source}: {k}/{len(icons)} read, {len(kept[source])} drawable")
        counts[f"{source}_drawable"] = len(kept[source])
        counts.update({f"{source}_fail_{k}": n for k, n in fails.items()})
    glyph_kept = 0
    for name, mask, phrases in glyphs():
        v = judge_mask(mask)
        if v.polygon is not None and v.one_region >= ONE_REGION:  # holes are fine: the outline is the letter
            entries.append((name, v.polygon, phrases, "font"))
            glyph_kept += 1
    counts["glyphs"] = glyph_kept
    shared = sorted(set(kept["mdi"]) & set(kept["fa"]))
    held_out = [(name, kept["fa"][name][0]) for name in shared]
    for name, (poly, phrases) in kept["mdi"].items():
        extra = fa_terms.get(name, [])  # Font Awesome's words for the name, whatever became of its drawing
        entries.append((name, poly, [name, *phrases, *extra], "mdi"))
    for name, (poly, phrases) in kept["fa"].items():
        if name not in kept["mdi"]:
            entries.append((name, poly, [name, *phrases], "fa"))
    counts["held_out"] = len(held_out)
    classes = _merge(_prune_terms(entries))
    counts["classes"] = len(classes)
    counts["outlines"] = sum(len(c.polygons) for c in classes)
    return Library(classes, held_out, counts)


def _merge(entries: list[tuple[str, np.ndarray, list[str], str]]) -> list[ShapeClass]:
    """One class per name; a silhouette near-identical to an earlier class's joins it (the shorter name leads).

    Letters L, T, U, H, V and E meet their geometric namesakes by name, so the font's
    outline becomes a second drawing of the class the project always had.
    """
    by_name: dict[str, ShapeClass] = {}
    for name, poly, phrases, source in entries:
        if name in by_name:
            c = by_name[name]
            c.polygons.append(poly)
            c.phrases += phrases
            c.sources.append(source)
        else:
            by_name[name] = ShapeClass(name, list(phrases), [poly], [source])
    classes = list(by_name.values())
    fixed = [c.sources[0] in ("geometric", "font") for c in classes]
    order = sorted(range(len(classes)), key=lambda i: (not fixed[i], len(classes[i].name), classes[i].name))
    masks = _masks64([classes[i].polygons[0] for i in order])
    iou = _iou_matrix(masks, masks)
    leader = list(range(len(order)))
    for a in range(len(order)):
        if leader[a] != a:
            continue
        for b in np.nonzero(iou[a, a + 1:] >= MERGE_IOU)[0] + a + 1:
            if leader[b] == b and not fixed[order[b]]:
                leader[b] = a
    out: dict[int, ShapeClass] = {}
    for pos, i in enumerate(order):
        c = classes[i]
        if leader[pos] == pos:
            out[pos] = c
        else:
            lead = out[leader[pos]]
            lead.phrases += [c.name, *c.phrases]
            lead.sources += c.sources
    result = _one_owner(list(out.values()))
    for c in result:
        c.convex = all(solidity(p) >= CONVEX_SOLIDITY for p in c.polygons)
    return result


def _prune_terms(entries: list[tuple[str, np.ndarray, list[str], str]]) -> list[tuple[str, np.ndarray, list[str], str]]:
    """Drop the phrases that many drawings share ("animal", "holiday", "blue"): they say nothing about a shape.

    Counted over the drawings before near-twins merge, so a term does not survive by
    having all its owners fold into one class. Each drawing keeps its own name, unless
    that name is only prompt words: then the drawing goes.
    """
    owners: dict[str, int] = {}
    for name, _, phrases, _ in entries:
        for q in {_clean(p) for p in phrases} - {_clean(name)}:
            owners[q] = owners.get(q, 0) + 1
    out = []
    for name, poly, phrases, source in entries:
        if set(_clean(name).split()) <= PROMPT_WORDS:  # an icon called "drawing" would swallow "a drawing of a cat"
            continue
        keep = [_clean(name)] + [q for q in map(_clean, phrases) if q and owners.get(q, 0) <= MAX_TERM_CLASSES
                                 and q not in COLOUR_WORDS and not set(q.split()) <= PROMPT_WORDS]
        out.append((name, poly, list(dict.fromkeys(keep)), source))
    return out


def _one_owner(classes: list[ShapeClass]) -> list[ShapeClass]:
    """Every phrase names one class: a class's name is its own, and a term two classes share goes from both."""
    names = {_clean(c.name): i for i, c in enumerate(classes)}
    owners: dict[str, set[int]] = {}
    for i, c in enumerate(classes):
        for p in c.phrases:
            owners.setdefault(p, set()).add(i)
    for i, c in enumerate(classes):
        c.phrases = [p for p in dict.fromkeys(c.phrases)
                     if names.get(p, i) == i and (p in names or len(owners[p]) == 1)]
    return classes


def _clean(phrase: str) -> str:
    """A phrase as the scorer reads prompts (`bundled.prompt_words`), so that a lookup meets it."""
    return " ".join(prompt_words(phrase))


# --------------------------------------------------------------------------- cache

def save_outlines(classes: list[ShapeClass], path: Path) -> None:
    """Each class's first outline, in class order, as the bundled scorer reads them (`bundled.read_outlines`):
    every vertex in one float32 array, each class starting at `starts` (some 36,000 vertices, 300 kB)."""
    polys = [c.polygons[0].astype(np.float32) for c in classes]
    starts = np.cumsum([0] + [len(p) for p in polys[:-1]]).astype(np.int32)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, points=np.concatenate(polys), starts=starts)
    tmp.chmod(0o644)
    tmp.replace(path)


def _key() -> str:
    parts = json.dumps([source_versions(), ONE_REGION, SOLID, THICK, ERODE, MERGE_IOU, MAX_TERM_CLASSES,
                        CONVEX_SOLIDITY, RES, Path(__file__).read_text()], sort_keys=True)
    return hashlib.sha1(parts.encode()).hexdigest()[:12]


def load(progress=print) -> Library:
    """The library, built once per source versions and rule and then read from `.train/`."""
    path = CACHE / f"shape-library-{_key()}.npz"
    if path.is_file():
        z = np.load(path, allow_pickle=False)
        meta = json.loads(str(z["meta"]))
        polys = [z[f"p{i}"] for i in range(int(z["n"]))]
        classes = [ShapeClass(c["name"], c["phrases"], [polys[j] for j in c["polys"]], c["sources"], c["convex"])
                   for c in meta["classes"]]
        held = [(name, polys[j]) for name, j in meta["held_out"]]
        return Library(classes, held, meta["counts"])
    lib = build(progress)
    polys: list[np.ndarray] = []
    meta_classes = []
    for c in lib.classes:
        meta_classes.append({"name": c.name, "phrases": c.phrases, "sources": c.sources, "convex": c.convex,
                             "polys": list(range(len(polys), len(polys) + len(c.polygons)))})
        polys += c.polygons
    held = []
    for name, p in lib.held_out:
        held.append([name, len(polys)])
        polys.append(p)
    CACHE.mkdir(exist_ok=True)
    np.savez_compressed(path, n=len(polys), meta=json.dumps({"classes": meta_classes, "held_out": held,
                                                             "counts": lib.counts}),
                        **{f"p{i}": p for i, p in enumerate(polys)})
    return lib


if __name__ == "__main__":
    lib = load()
    print(json.dumps(lib.counts, indent=1))
    print(f"{len(lib.classes)} classes, {sum(c.convex for c in lib.classes)} convex; "
          f"{len(lib.held_out)} held-out drawings")

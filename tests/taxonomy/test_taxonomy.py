import pickle

import numpy as np
import pytest

from labelgen.errors import ConfigError
from labelgen.spec import IGNORE_CLASS
from labelgen.taxonomy import default_taxonomy, load_taxonomy
from labelgen.taxonomy.names import normalize_name

# SFD2's object150_info_ext.csv `Label` column, ADE index 1..150 (regression guard for the copy)
SFD2_ADE_CLASSES = ("110131111311211103012011110000111111101111111100111111111111011111310011011121112100"
                    "111111201101111111220111101110112111211111220111121111121111101111")

# the `name` column of SFD2's ADE20K-150 table, object150_info_ext.csv (its first word of each ADE20K name)
SFD2_ADE_NAMES_TEXT = """
wall building sky floor tree ceiling road bed windowpane grass cabinet sidewalk person earth door
table mountain plant curtain chair car water painting sofa shelf house sea mirror rug field armchair
seat fence desk rock wardrobe lamp bathtub railing cushion base box column signboard chest counter
sand sink skyscraper fireplace refrigerator grandstand path stairs runway case pool pillow screen
stairway river bridge bookcase blind coffee toilet flower book hill bench countertop stove palm
kitchen computer swivel boat bar arcade hovel bus towel light truck tower chandelier awning
streetlight booth television airplane dirt apparel pole land bannister escalator ottoman bottle
buffet poster stage van ship fountain conveyer canopy washer plaything swimming stool barrel basket
waterfall tent bag minibike cradle oven ball food step tank trade microwave pot animal bicycle lake
dishwasher screen blanket sculpture hood sconce vase traffic tray ashcan fan pier crt plate monitor
bulletin shower radiator glass clock flag"""

# detectron2's ADE20K_SEM_SEG_CATEGORIES: the short names a detectron2 ADE-150 vocabulary carries
D2_ADE150 = [
    "wall", "building", "sky", "floor", "tree", "ceiling", "road, route", "bed", "window ", "grass", "cabinet",
    "sidewalk, pavement", "person", "earth, ground", "door", "table", "mountain, mount", "plant", "curtain",
    "chair", "car", "water", "painting, picture", "sofa", "shelf", "house", "sea", "mirror", "rug", "field",
    "armchair", "seat", "fence", "desk", "rock, stone", "wardrobe, closet, press", "lamp", "tub", "rail",
    "cushion", "base, pedestal, stand", "box", "column, pillar", "signboard, sign",
    "chest of drawers, chest, bureau, dresser", "counter", "sand", "sink", "skyscraper", "fireplace",
    "refrigerator, icebox", "grandstand, covered stand", "path", "stairs", "runway",
    "case, display case, showcase, vitrine", "pool table, billiard table, snooker table", "pillow",
    "screen door, screen", "stairway, staircase", "river", "bridge, span", "bookcase", "blind, screen",
    "coffee table", "toilet, can, commode, crapper, pot, potty, stool, throne", "flower", "book", "hill",
    "bench", "countertop", "stove", "palm, palm tree", "kitchen island", "computer", "swivel chair", "boat",
    "bar", "arcade machine", "hovel, hut, hutch, shack, shanty", "bus", "towel", "light", "truck", "tower",
    "chandelier", "awning, sunshade, sunblind", "street lamp", "booth", "tv", "plane", "dirt track", "clothes",
    "pole", "land, ground, soil", "bannister, banister, balustrade, balusters, handrail",
    "escalator, moving staircase, moving stairway", "ottoman, pouf, pouffe, puff, hassock", "bottle",
    "buffet, counter, sideboard", "poster, posting, placard, notice, bill, card", "stage", "van", "ship",
    "fountain", "conveyer belt, conveyor belt, conveyer, conveyor, transporter", "canopy",
    "washer, automatic washer, washing machine", "plaything, toy", "pool", "stool", "barrel, cask",
    "basket, handbasket", "falls", "tent", "bag", "minibike, motorbike", "cradle", "oven", "ball",
    "food, solid food", "step, stair", "tank, storage tank", "trade name", "microwave", "pot", "animal",
    "bicycle", "lake", "dishwasher", "screen", "blanket, cover", "sculpture", "hood, exhaust hood", "sconce",
    "vase", "traffic light", "tray", "trash can", "fan", "pier", "crt screen", "plate", "monitor",
    "bulletin board", "shower", "radiator", "glass, drinking glass", "clock", "flag",
]


@pytest.fixture(scope="module")
def taxonomy():
    return default_taxonomy()


def test_ade_table_keeps_sfd2_classes(taxonomy):
    ade = taxonomy.tables[0]
    assert "".join(str(e.category) for e in ade.entries) == SFD2_ADE_CLASSES


def test_every_ade_name_and_synonym_maps_to_its_row(taxonomy):
    for entry in taxonomy.tables[0].entries:
        for name in (entry.name,) + entry.synonyms:
            if normalize_name(name) == "ground":    # the one documented conflict, see tables/README.md
                continue
            assert taxonomy.lookup(name) == entry.category, name


def test_sfd2_names_map_row_by_row_except_pool(taxonomy):
    expected = [int(c) for c in SFD2_ADE_CLASSES]
    names = SFD2_ADE_NAMES_TEXT.split()
    got = [taxonomy.lookup(name) for name in names]
    differ = [(name, g, e) for name, g, e in zip(names, got, expected) if g != e]
    assert differ == [("pool", 0, 1)]   # SFD2's 'pool' is the pool table; here 'pool' is the swimming pool


def test_detectron2_ade_vocabulary_maps_row_by_row(taxonomy):
    expected = [int(c) for c in SFD2_ADE_CLASSES]
    assert [taxonomy.lookup(name) for name in D2_ADE150] == expected


def test_every_coco_panoptic_name_maps_to_its_row(taxonomy):
    coco = taxonomy.tables[1]
    assert len(coco.entries) == 133
    for entry in coco.entries:
        found = taxonomy.resolve(entry.name)
        assert found is not None and found.category == entry.category, entry.name
        assert found.rule in ("name", "synonym")


def test_no_conflicts_besides_ground(taxonomy):
    assert [c.key for c in taxonomy.conflicts] == ["ground"]
    assert taxonomy.lookup("ground") == 1


@pytest.mark.parametrize("name, expected", [
    ("sky", 0), ("person", 2), ("tree", 3), ("building", 1), ("car", 2), ("grass-merged", 3),
    ("water-other", 0), ("sky-other-merged", 0), ("building-other-merged", 1), ("wall-brick", 1),
    ("mirror-stuff", 0), ("window-other", 1), ("tent", 1), ("food-other-merged", 2), ("potted plant", 3),
])
def test_spot_checks(taxonomy, name, expected):
    assert taxonomy.lookup(name) == expected


@pytest.mark.parametrize("name, category, rule, matched", [
    ("Edifice", 1, "synonym", "edifice"),                   # synonym, case
    ("palm tree", 0, "synonym", "palm tree"),                # SFD2: palm volatile, not 'tree'
    ("Double-Decker", 2, "synonym", "double decker"),
    ("sky-other", 0, "suffix", "sky"),                       # COCO suffix dropped
    ("plant-other", 3, "suffix", "plant"),
    ("Trees", 3, "plural", "tree"),
    ("wall-concrete", 1, "hyphen_head", "wall"),             # COCO-stuff style head word
    ("pickup_truck", 0, "head_noun", "truck"),               # LVIS style, head noun
    ("tree trunk", 3, "keyword", "trunk"),
    ("tourists", 2, "keyword", "tourist"),
])
def test_rules(taxonomy, name, category, rule, matched):
    found = taxonomy.resolve(name)
    assert (found.category, found.rule, found.matched) == (category, rule, matched)


def test_alternatives_strict_rules_before_loose(taxonomy):
    # 'foo tree' would resolve loosely (head noun) but 'edifice' resolves strictly: strict wins
    found = taxonomy.resolve("foo tree, edifice")
    assert (found.alternative, found.category, found.rule) == ("edifice", 1, "synonym")
    found = taxonomy.resolve("xyzzy, foo tree")
    assert (found.alternative, found.category, found.rule) == ("foo tree", 3, "head_noun")


def test_unknown_names_get_fallback_and_are_tallied():
    taxonomy = load_taxonomy()
    taxonomy.unknown.clear()
    assert taxonomy.lookup("flux capacitor") is None
    assert taxonomy.lookup("") is None
    assert taxonomy.classify("flux capacitor", IGNORE_CLASS) == 255
    assert taxonomy.classify("flux capacitor", 1) == 1
    assert taxonomy.classify("sky", 1) == 0
    assert taxonomy.unknown == {"flux capacitor": 2}
    with pytest.raises(ConfigError):
        taxonomy.classify("sky", 7)


def test_classify_many(taxonomy):
    out = taxonomy.classify_many(["sky", "building", "person", "grass", "qwzx"])
    assert out.dtype == np.uint8 and out.tolist() == [0, 1, 2, 3, 255]
    assert taxonomy.classify_many(np.array(["qwzx", "tree"]), 1).tolist() == [1, 3]


def test_hash_is_stable_and_content_based(tmp_path, taxonomy):
    fresh = default_taxonomy.__wrapped__()
    assert fresh is not taxonomy and fresh.hash() == taxonomy.hash() and len(taxonomy.hash()) == 64
    assert pickle.loads(pickle.dumps(taxonomy)).hash() == taxonomy.hash()   # travels to dask workers
    a, b = tmp_path / "a.csv", tmp_path / "sub_b.csv"
    a.write_text("name,category\nsky,stable\n")
    b.write_text("name,category\nsky,stable\n")
    assert taxonomy.with_table(a).hash() == taxonomy.with_table(b).hash() != taxonomy.hash()


def test_user_table_overrides_and_extends(tmp_path, taxonomy):
    path = tmp_path / "mine.csv"
    path.write_text("name,synonyms,category,category_name,note\n"
                    "sky,,1,stable,indoor dome painted as sky\n"
                    "flux capacitor,capacitor|flux,2,,\n"
                    "gazebo,,,short_term,\n")
    mine = load_taxonomy([path])
    assert mine.lookup("sky") == 1 and mine.resolve("sky").source == "user:mine.csv"
    assert mine.lookup("Flux_Capacitor") == 2 and mine.lookup("capacitor") == 2
    assert mine.lookup("gazebo") == 3
    assert mine.lookup("sky-other-merged") == 0        # an exact COCO name still beats the user 'sky' head
    assert taxonomy.lookup("sky") == 0                   # default untouched

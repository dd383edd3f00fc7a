"""Vocabulary tables for the rule-based query parser (methods/corefgs/parse.py).

Plain English word lists written for the parser: object synonyms onto the benchmark's 30
categories, colour words onto its 12 colour names, relation paraphrases, and the closed word
classes (determiners, auxiliaries, adverbs, verbs, politeness, scene filler) that separate a
noun phrase from what surrounds it. Nothing here is read from the query generator.
"""

from __future__ import annotations

# the benchmark's vocabulary (category ids and their words) is the core's
from coquad.categories import CATEGORIES, category_word

#: Multi-word synonym phrases (each maps via its own category entry below).
_MULTI: dict[str, str] = {
    "coffee table": "table",
    "dining table": "table",
    "side table": "table",
    "end table": "table",
    "kitchen table": "table",
    "dinner table": "table",
    "console table": "table",
    "glass table": "table",
    "round table": "table",
    "work table": "table",
    "lamp table": "table",
    "dining chair": "chair",
    "office chair": "chair",
    "desk chair": "chair",
    "kitchen chair": "chair",
    "side chair": "chair",
    "arm chair": "armchair",
    "easy chair": "armchair",
    "lounge chair": "armchair",
    "club chair": "armchair",
    "wing chair": "armchair",
    "wingback chair": "armchair",
    "reading chair": "armchair",
    "love seat": "sofa",
    "sofa bed": "sofa",
    "double bed": "bed",
    "single bed": "bed",
    "bunk bed": "bed",
    "king bed": "bed",
    "queen bed": "bed",
    "chest of drawers": "cabinet",
    "chest of drawer": "cabinet",
    "drawer unit": "cabinet",
    "file cabinet": "cabinet",
    "filing cabinet": "cabinet",
    "night stand": "nightstand",
    "bedside table": "nightstand",
    "night table": "nightstand",
    "bedside cabinet": "nightstand",
    "bed table": "nightstand",
    "clothes cabinet": "wardrobe",
    "book shelf": "shelf",
    "shelving unit": "shelf",
    "wall shelf": "shelf",
    "shelf unit": "shelf",
    "writing desk": "desk",
    "office desk": "desk",
    "work desk": "desk",
    "computer desk": "desk",
    "study desk": "desk",
    "tv stand": "tv_stand",
    "tv unit": "tv_stand",
    "tv cabinet": "tv_stand",
    "tv table": "tv_stand",
    "tv console": "tv_stand",
    "tv bench": "tv_stand",
    "media console": "tv_stand",
    "media unit": "tv_stand",
    "entertainment center": "tv_stand",
    "entertainment centre": "tv_stand",
    "entertainment unit": "tv_stand",
    "television stand": "tv_stand",
    "television cabinet": "tv_stand",
    "television unit": "tv_stand",
    "floor lamp": "floor_lamp",
    "standing lamp": "floor_lamp",
    "floor light": "floor_lamp",
    "standard lamp": "floor_lamp",
    "tall lamp": "floor_lamp",
    "floor standing lamp": "floor_lamp",
    "table lamp": "table_lamp",
    "desk lamp": "table_lamp",
    "bedside lamp": "table_lamp",
    "reading lamp": "table_lamp",
    "night lamp": "table_lamp",
    "desk light": "table_lamp",
    "potted plant": "plant",
    "house plant": "plant",
    "plant pot": "plant",
    "flower pot": "plant",
    "pot plant": "plant",
    "indoor plant": "plant",
    "small plant": "plant_small",
    "little plant": "plant_small",
    "tiny plant": "plant_small",
    "mini plant": "plant_small",
    "small potted plant": "plant_small",
    "cardboard box": "box",
    "storage box": "box",
    "trash can": "bin",
    "garbage can": "bin",
    "waste basket": "bin",
    "rubbish bin": "bin",
    "trash bin": "bin",
    "garbage bin": "bin",
    "waste bin": "bin",
    "litter bin": "bin",
    "wastepaper basket": "bin",
    "recycling bin": "bin",
    "bar stool": "stool",
    "foot stool": "stool",
    "floor mat": "rug",
    "area rug": "rug",
    "picture frame": "picture",
    "photo frame": "picture",
    "art print": "picture",
    "wall clock": "clock",
    "alarm clock": "clock",
    "computer screen": "monitor",
    "computer monitor": "monitor",
    "pc monitor": "monitor",
    "notebook computer": "laptop",
    "laptop computer": "laptop",
    "tv set": "tv",
    "tv screen": "tv",
    "television set": "tv",
    "flat screen": "tv",
    "flat screen tv": "tv",
    "coffee mug": "mug",
    "coffee cup": "mug",
    "tea cup": "mug",
    "flower vase": "vase",
    "water bottle": "bottle",
    "wine bottle": "bottle",
    "throw pillow": "pillow",
    "sofa cushion": "pillow",
}

#: Single-word synonyms (singular) → category id.
_SINGLE: dict[str, str] = {
    "table": "table",
    "worktable": "table",
    "chair": "chair",
    "seat": "chair",
    "armchair": "armchair",
    "recliner": "armchair",
    "lounger": "armchair",
    "sofa": "sofa",
    "couch": "sofa",
    "settee": "sofa",
    "loveseat": "sofa",
    "divan": "sofa",
    "sectional": "sofa",
    "bed": "bed",
    "cabinet": "cabinet",
    "cupboard": "cabinet",
    "dresser": "cabinet",
    "drawers": "cabinet",
    "drawer": "cabinet",
    "sideboard": "cabinet",
    "nightstand": "nightstand",
    "nighttable": "nightstand",
    "wardrobe": "wardrobe",
    "closet": "wardrobe",
    "armoire": "wardrobe",
    "shelf": "shelf",
    "bookshelf": "shelf",
    "bookcase": "shelf",
    "shelving": "shelf",
    "desk": "desk",
    "plant": "plant",
    "houseplant": "plant",
    "flowerpot": "plant",
    "succulent": "plant_small",
    "cactus": "plant_small",
    "box": "box",
    "crate": "box",
    "carton": "box",
    "bin": "bin",
    "wastebasket": "bin",
    "dustbin": "bin",
    "trashcan": "bin",
    "stool": "stool",
    "barstool": "stool",
    "footstool": "stool",
    "ottoman": "stool",
    "pouf": "stool",
    "rug": "rug",
    "carpet": "rug",
    "mat": "rug",
    "doormat": "rug",
    "picture": "picture",
    "painting": "picture",
    "poster": "picture",
    "photo": "picture",
    "photograph": "picture",
    "frame": "picture",
    "artwork": "picture",
    "canvas": "picture",
    "portrait": "picture",
    "clock": "clock",
    "monitor": "monitor",
    "screen": "monitor",
    "display": "monitor",
    "laptop": "laptop",
    "notebook": "laptop",
    "computer": "laptop",
    "macbook": "laptop",
    "tv": "tv",
    "television": "tv",
    "telly": "tv",
    "flatscreen": "tv",
    "mug": "mug",
    "cup": "mug",
    "teacup": "mug",
    "book": "book",
    "novel": "book",
    "textbook": "book",
    "paperback": "book",
    "hardback": "book",
    "vase": "vase",
    "bottle": "bottle",
    "flask": "bottle",
    "bowl": "bowl",
    "dish": "bowl",
    "pillow": "pillow",
    "cushion": "pillow",
    "nightlight": "table_lamp",
    "lampshade": "table_lamp",
}

#: Head phrase → category id (single and multi-word).
SYNONYMS: dict[str, str] = {**_SINGLE, **_MULTI}
for _c in CATEGORIES:
    SYNONYMS.setdefault(category_word(_c), _c)
    SYNONYMS.setdefault(_c.replace("_", " "), _c)
#: Longest synonym phrase, in words.
MAX_SYNONYM = max(len(k.split()) for k in SYNONYMS)

#: Colour words → one of the 12 benchmark colour names.
COLOUR_NAMES = (
    "red",
    "green",
    "blue",
    "yellow",
    "white",
    "black",
    "grey",
    "brown",
    "orange",
    "purple",
    "pink",
    "beige",
)
COLOUR_MAP: dict[str, str] = {c: c for c in COLOUR_NAMES}
COLOUR_MAP.update(
    {
        "gray": "grey",
        "silver": "grey",
        "charcoal": "grey",
        "slate": "grey",
        "ash": "grey",
        "crimson": "red",
        "scarlet": "red",
        "maroon": "red",
        "burgundy": "red",
        "cherry": "red",
        "ruby": "red",
        "navy": "blue",
        "azure": "blue",
        "cyan": "blue",
        "turquoise": "blue",
        "teal": "blue",
        "cobalt": "blue",
        "indigo": "blue",
        "aqua": "blue",
        "lime": "green",
        "olive": "green",
        "emerald": "green",
        "mint": "green",
        "sage": "green",
        "gold": "yellow",
        "golden": "yellow",
        "mustard": "yellow",
        "lemon": "yellow",
        "tan": "beige",
        "khaki": "beige",
        "cream": "beige",
        "ivory": "beige",
        "sand": "beige",
        "sandy": "beige",
        "taupe": "beige",
        "violet": "purple",
        "lilac": "purple",
        "lavender": "purple",
        "magenta": "purple",
        "mauve": "purple",
        "plum": "purple",
        "rose": "pink",
        "salmon": "pink",
        "fuchsia": "pink",
        "chocolate": "brown",
        "coffee": "brown",
        "tawny": "brown",
        "amber": "orange",
        "peach": "orange",
        "coral": "orange",
        "snow": "white",
        "ebony": "black",
        "jet": "black",
    }
)
#: "-ish"/"-y" colour forms → colour name.
COLOUR_ISH: dict[str, str] = {
    "reddish": "red",
    "redish": "red",
    "greenish": "green",
    "bluish": "blue",
    "blueish": "blue",
    "yellowish": "yellow",
    "yellowy": "yellow",
    "whitish": "white",
    "whiteish": "white",
    "blackish": "black",
    "greyish": "grey",
    "grayish": "grey",
    "greyey": "grey",
    "brownish": "brown",
    "orangish": "orange",
    "orangeish": "orange",
    "orangey": "orange",
    "orangy": "orange",
    "purplish": "purple",
    "purpleish": "purple",
    "pinkish": "pink",
    "pinky": "pink",
    "beigeish": "beige",
    "beigey": "beige",
}
#: Words that only colour ("light blue", "dark red") and stay as attributes.
COLOUR_SHADES = frozenset("light dark pale bright deep pastel vivid muted".split())

#: Non-colour attribute words (material, size, shape, state).
OTHER_ATTRIBUTES = frozenset(
    (
        "wooden wood metal metallic glass plastic leather fabric ceramic marble stone velvet steel "
        "wicker rattan cotton wool iron brass chrome concrete paper porcelain oak pine "
        "big large small little tiny tall short huge long wide narrow round square rectangular "
        "oval striped patterned plain open closed empty full old new modern vintage antique shiny "
        "matte colourful colorful soft low high thin thick fat skinny giant massive mini "
        "upholstered framed potted folded"
    ).split()
)

#: Superlative size words → unary relation.
SIZE_SUPERLATIVES = {
    "biggest": "biggest",
    "largest": "biggest",
    "hugest": "biggest",
    "tallest": "biggest",
    "smallest": "smallest",
    "tiniest": "smallest",
    "littlest": "smallest",
    "shortest": "smallest",
}

ORDINALS = {
    "first": 1,
    "1st": 1,
    "second": 2,
    "2nd": 2,
    "third": 3,
    "3rd": 3,
    "fourth": 4,
    "4th": 4,
    "fifth": 5,
    "5th": 5,
}

#: Relation paraphrases beyond `coquad.relations.RELATIONS[*].phrases` (these come first).
EXTRA_PHRASES: dict[str, tuple[str, ...]] = {
    "left_of": (
        "on the left of",
        "to the left side of",
        "on the left hand side of",
        "to the left hand side of",
        "left hand side of",
        "at the left of",
        "at the left side of",
        "on the lefthand side of",
        "leftward of",
        "left side of",
        "on the left",
        "to the left",
        "on the left side",
        "on the left hand side",
        "to the left hand side",
        "at the left end of",
        "on the left end of",
        "at the left edge of",
        "left end of",
    ),
    "right_of": (
        "on the right of",
        "to the right side of",
        "on the right hand side of",
        "to the right hand side of",
        "right hand side of",
        "at the right of",
        "at the right side of",
        "on the righthand side of",
        "rightward of",
        "right side of",
        "on the right",
        "to the right",
        "on the right side",
        "on the right hand side",
        "to the right hand side",
        "at the right end of",
        "on the right end of",
        "at the right edge of",
        "right end of",
    ),
    "in_front_of": ("in the front of", "at the front of", "ahead of", "in front", "just in front of"),
    "behind": ("at the back of", "in the back of", "beyond", "back behind", "to the back of", "round the back of"),
    "on": (
        "on the top of",
        "atop",
        "upon",
        "onto",
        "on to",
        "on top",
    ),
    "above": ("up above", "hanging above", "hanging over", "higher up above", "over the top of"),
    "beneath": ("under neath", "down below", "lower down below", "down under"),
    "inside": ("inside of", "within", "in the inside of", "contained in", "stored in", "into"),
    "next_to": (
        "by",
        "alongside",
        "adjacent to",
        "near to",
        "nearby",
        "besides",
        "at the side of",
        "by the side of",
        "close by",
        "closely to",
        "right by",
        "neighbouring",
        "neighboring",
        "up against",
        "against",
        "along side",
        "along",
        "at",
        "close beside",
        "right beside",
        "near by",
        "nearer to",
        "next door to",
        "at the foot of",
        "at the end of",
        "at the edge of",
        "at the base of",
        "at the head of",
        "at the foot end of",
    ),
    "far_from": (
        "distant from",
        "a long way from",
        "away from",
        "far off from",
        "a long way away from",
        "well away from",
    ),
    "higher_than": ("placed higher than", "taller than"),
    "lower_than": ("placed lower than", "shorter than"),
    "bigger_than": ("greater than", "huger than", "wider than"),
    "smaller_than": ("tinier than", "littler than", "narrower than"),
    "between": ("between", "in between", "in the middle between", "in the middle of", "betwen"),
    "closest_to": (
        "closest to",
        "nearest to",
        "closest",
        "nearest",
        "the closest to",
        "the nearest to",
        "most near to",
        "nearest the",
        "closest by",
        "closest towards",
    ),
    "farthest_from": (
        "farthest from",
        "furthest from",
        "farthest away from",
        "furthest away from",
        "most distant from",
        "most distant",
        "the most distant",
        "farthest",
        "furthest",
        "farthest away",
        "furthest away",
    ),
}

#: Landmark heads that name no object (scene parts, places, pronouns): a relation to one is filler.
FILLER_NOUNS = frozenset(
    (
        "floor ground wall walls ceiling there here room side corner middle centre center space area "
        "place spot background foreground front back top bottom edge end me you us it them him her "
        "myself yourself one scene view picture_of image left right house home kitchen bedroom "
        "living livingroom lounge office hallway"
    ).split()
)
#: Landmark words that mean the speaker / camera ("closest to me", "nearest the camera").
SPEAKER_WORDS = frozenset("me you us myself yourself ourselves camera viewer observer robot i we here".split())

DETERMINERS = frozenset(
    "the a an this that these those some any my your its their our his her each every another".split()
)
RELATIVE = frozenset("that which who whom whose where when while".split())
AUXILIARIES = frozenset(
    "is are was were be been being am has have had having does do did can could will would shall should "
    "may might must got gets get".split()
)
NEGATORS = frozenset("not no never nowhere nothing".split())
POLITENESS = frozenset("please pls plz thanks thank thx ty cheers kindly".split())
CONJUNCTIONS = frozenset("and or but so because if then though although nor".split())
ADVERBS = frozenset(
    (
        "up down just right directly exactly immediately currently somewhere also too only really "
        "there here over now still actually basically approximately roughly kind sort probably "
        "maybe perhaps slightly almost nearly placed somewhat quite pretty rather fairly "
        "straight back closely partly partially mostly fully completely apparently clearly "
        "visible visibly"
    ).split()
)
#: Verb forms that sit between an object and its relation ("stands", "is hidden", "hangs").
VERBS = frozenset(
    (
        "stand stands standing stood sit sits sitting sat lie lies lying lay laid rest rests resting "
        "hang hangs hanging hung lean leans leaning leant stay stays staying remain remains "
        "remaining appear appears appearing seem seems seeming go goes going find found locate "
        "located place placed positioned position situated set put kept keep keeps stored store "
        "mounted hidden hide hides hiding tucked shoved pushed pulled parked left lying sitting "
        "seated perched propped stacked piled displayed shown show seen see sees visible "
        "installed attached fixed nailed hooked leaned posed arranged lined sat laying "
        "living lives live belongs belong belonging facing faces face looks look looking "
        "wedged squeezed jammed crammed dumped dropped thrown tossed waiting waits "
        "called named"
    ).split()
)
#: Imperative / request words that may open a query ("go to", "pick up", "tell me where").
COMMAND_WORDS = frozenset(
    (
        "find show locate highlight segment select detect identify mark get give pick grab fetch "
        "point look search ground bring take tell hand pass go move walk navigate head drive "
        "please ok okay hey hi hello yo robot bot buddy assistant computer can could would will "
        "you me us i im i'm want need mean like to for at out up over where which what whats is "
        "are there it its it's um uh so well now then just also see spot notice check "
        "help let lets let's try am looking think guess"
    ).split()
)
#: Extra everyday words the typo corrector must leave alone (neighbours of vocabulary words).
COMMON_WORDS = frozenset(
    (
        "door doors window windows curtain curtains blind blinds cat dog person man woman kid "
        "child toy toys ball bag bags basket shoe shoes coat hat lamp lamps light lights "
        "kitchen bathroom sink oven fridge stove counter mirror towel plate plates glass knife "
        "fork spoon pan pot pots jar jars can cans tin phone remote keyboard mouse speaker "
        "speakers printer router cable cables wire book books paper papers pen pencil note "
        "notes card cards letter bench benches sofa stairs stair step steps rail railing "
        "radiator heater fan vent socket switch plug outlet painting frame frames ceiling "
        "floor wall walls corner edge side sides front back top bottom middle centre center "
        "half part piece pieces item items object objects thing things stuff one ones other "
        "another each both either same different first last next near close far away "
        "left right tall table tables tale cable stable sable fable able bowl bowls bowel "
        "towel towels vast base case cast mist must list lust most post past fast "
        "chain chains chair chairs hair stair choir charm cheer boxer boxes bone bond "
        "bend band bind bins bing ring rung rugs hug bug mud mug mugs mag pint pine pink "
        "pinky link sink wink desk disk dusk dish dash bath bead bear beer beef bend bent "
        "lamb lame camp damp ramp stool stole stood spool school tool tools pool cool wool "
        "sofa soda coda shelf self shell shall shelves clock click cloak block flock "
        "mat map man mad bed bet bad bud red rod reed read ready rope robe role rule "
        "monitor laptop lapdog plant plane plans plant planet slant glance pillow willow "
        "yellow fellow hollow follow billow bottle battle bottom button butter better "
        "beside besides inside outside aside beneath underneath below above about "
        "behind blind bind hind kind mind find wind front frost frown from form farm "
        "under undo until upon upper onto into unto over oven open even ever "
        "between beneath betwixt near neat next text nest best rest test left lift loft "
        "lefty right night might sight fight light tight bright rights color colour "
        "colored coloured painted shade shades tone hue darker lighter brighter "
        "cover covers lid lids leg legs arm arms seat seats handle handles door knob "
        "cushioned box bow bowling boxy vase vases base bases bass pass mass gas "
        "rug hug mug bug dug jug jugs plug tug chug thug "
        "tv tvs screen screens scream stream cream dream green greet grey gray grew "
        "blue glue clue true brown crown drown frown black block slack stack back "
        "white while whole whale write wire purple people pink ping pine "
        "orange range strange beige being begin "
        "blanket blankets sheet sheets duvet quilt throw rug towel curtain fireplace windowsill "
        "window sill counter countertop fridge freezer microwave dishwasher sink tap faucet bar "
        "basket baskets flower flowers fruit vegetable bread plate tray jug kettle toaster "
        "teapot glasses candle candles statue figurine sculpture trophy ornament speaker "
        "headphones guitar piano drum bicycle bike umbrella suitcase backpack handbag purse "
        "wallet keys key phone tablet charger lampshade bulb doorway hallway staircase stairs "
        "balcony shower bathtub toilet mirror drawer drawers blind stand stands standing "
        "finding finder found mind minding filling falling failing talking walking taking "
        "tables chairs beds boxes lamps plants books bottles bowls vases mugs cups "
        "cushions pillows rugs desks shelves stools bins clocks monitors laptops"
    ).split()
)

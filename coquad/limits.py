"""The limits every reader checks before it decodes or expands anything (docs/FORMAT.md §1.2).

One place for them, so the validator, the evaluator and `coquad check` refuse the same inputs,
and a hostile file costs a bounded amount of time and memory before it is refused.
"""

#: A JSON file (submission.json with RLE masks of many scenes is the largest honest one, ~50 MB).
MAX_JSON_BYTES = 512 << 20
#: Nesting of arrays and objects in any JSON file (the formats need ≤ 8).
MAX_JSON_DEPTH = 64
#: Digits of an integer literal in JSON (run lengths ≤ 2³² need 10; a 400-digit one is an attack).
MAX_INT_DIGITS = 20
#: Characters of a number literal with a fraction or exponent.
MAX_FLOAT_CHARS = 64

#: Either side of any image coquad reads (PNG header, RLE `size`), and its pixel count.
MAX_IMAGE_SIDE = 16384
MAX_IMAGE_PIXELS = 64 << 20

#: Submitted similarities: the scale and |translation| (metres) a registration may claim.
MIN_SCALE, MAX_SCALE = 1e-6, 1e6
MAX_TRANSLATION_M = 1e6
#: Submitted trajectory positions (metres, each coordinate).
MAX_POSITION_M = 1e6

#: A submission archive: members, total uncompressed bytes, the ratio of uncompressed to
#: compressed size of any member larger than RATIO_MIN_BYTES (PNG and RLE JSON stay far below),
#: and the length of a member's name.
MAX_ZIP_MEMBERS = 200_000
MAX_ZIP_BYTES = 8 << 30
MAX_ZIP_RATIO = 200
RATIO_MIN_BYTES = 1 << 20
MAX_ZIP_NAME_BYTES = 1024
MAX_PATH_PART_BYTES = 255

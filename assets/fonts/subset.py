"""Makes Inter-wavedb.otf from Inter Regular (fonts-inter): the characters a chart's labels
plausibly hold, with the tailed lowercase l and the serifed capital I (Inter's cv05 and cv08)
in place of the plain ones, so that `l0` reads unlike `10` and `I0` without OpenType
features, which the rasteriser does not apply.

    python3 subset.py /usr/share/fonts/opentype/inter/Inter-Regular.otf Inter-wavedb.otf

Needs fontTools (`pip install fonttools`).
"""

import sys

from fontTools import subset
from fontTools.ttLib import TTFont

RANGES = [
    (0x0020, 0x007E),  # Basic Latin
    (0x00A0, 0x024F),  # Latin-1, Latin Extended-A and -B
    (0x0370, 0x03FF),  # Greek
    (0x0400, 0x04FF),  # Cyrillic
    (0x2000, 0x206F),  # General Punctuation
    (0x2070, 0x209F),  # super- and subscripts
    (0x20AC, 0x20AC),  # euro
    (0x2100, 0x214F),  # letterlike symbols
    (0x2190, 0x21FF),  # arrows
    (0x2200, 0x22FF),  # mathematical operators
    (0x25A1, 0x25A1),  # the box drawn for a character outside the font
]


def feature_mapping(font, tag):
    """The single substitutions of feature `tag`."""
    gsub = font["GSUB"].table
    out = {}
    for record in gsub.FeatureList.FeatureRecord:
        if record.FeatureTag != tag:
            continue
        for index in record.Feature.LookupListIndex:
            for sub in gsub.LookupList.Lookup[index].SubTable:
                sub = getattr(sub, "ExtSubTable", sub)
                out.update(getattr(sub, "mapping", {}))
    return out


def main(src, dst):
    font = TTFont(src)
    alternates = {**feature_mapping(font, "cv05"), **feature_mapping(font, "cv08")}
    for table in font["cmap"].tables:
        if table.isUnicode():
            for code, glyph in list(table.cmap.items()):
                if glyph in alternates:
                    table.cmap[code] = alternates[glyph]
    options = subset.Options()
    options.hinting = False
    options.layout_features = ["kern"]
    options.drop_tables += ["GSUB"]
    options.name_IDs = ["*"]
    sub = subset.Subsetter(options)
    codes = [c for lo, hi in RANGES for c in range(lo, hi + 1)]
    sub.populate(unicodes=codes)
    sub.subset(font)
    font.save(dst)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

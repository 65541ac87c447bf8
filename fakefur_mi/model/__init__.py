"""Goldman's fake fur model and what this project adds to it, as plain Dr.Jit functions.

One module a part; each imports the core (and the parts below it), never the other
way round:

- :mod:`.core`: Goldman's single-scattering model (MODEL.md), and ``FurParams``;
- :mod:`.curved`: the path through the layer over curved skin;
- :mod:`.fibre`: the fibre-normalised reference hair;
- :mod:`.multiple`: the multiply scattered light;
- :mod:`.split`: the coat split with strands (the hybrid);
- :mod:`.coat`: the coat as the plugins see it, composing the above;
- :mod:`.layer`: the fur layer past the skin.
"""

from __future__ import annotations

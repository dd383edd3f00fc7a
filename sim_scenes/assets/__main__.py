"""`python -m sim_scenes.assets --gallery out.png`: the gallery of every category (sim_scenes.assets.gallery)."""

from sim_scenes.assets.gallery import main

raise SystemExit(main())

#!/bin/sh
# Redraws docs/architecture.svg and docs/architecture.png (about 1400 px wide)
# from docs/architecture.dot. Needs graphviz (apt-get install graphviz).
cd "$(dirname "$0")/../docs" || exit 1
dot -Tsvg architecture.dot -o architecture.svg && dot -Tpng -Gdpi=74 architecture.dot -o architecture.png

#!/bin/sh
# The linker driver for this target (.cargo/config.toml): `cc` with mold when
# mold is installed (scripts/setup.sh installs it), else `cc` with the
# default linker, said once per build folder on stderr and in
# target/link-fast.txt. Linking the test binary takes seconds with mold and
# much longer without it (docs/CONTRIBUTING.md has the figures).
if command -v mold >/dev/null 2>&1; then
  exec cc -fuse-ld=mold "$@"
fi
note="${CARGO_TARGET_DIR:-target}/link-fast.txt"
if [ ! -f "$note" ]; then
  echo "link-fast: mold is not installed; linking with the default linker (slower; scripts/setup.sh installs mold)" >&2
  mkdir -p "$(dirname "$note")" 2>/dev/null && echo "default linker: mold not installed" >"$note" 2>/dev/null
fi
exec cc "$@"

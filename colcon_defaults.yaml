# The root is itself a package, so colcon does not descend into msg_defs/ on its own.
# Use with: COLCON_DEFAULTS_FILE="$PWD/colcon_defaults.yaml" colcon build
list: {base-paths: [".", "msg_defs"]}
build: {base-paths: [".", "msg_defs"]}
test: {base-paths: [".", "msg_defs"]}

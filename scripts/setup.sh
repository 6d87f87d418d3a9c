# Sourced by the other scripts: installs what a fresh machine lacks, once, and sets the environment.
# - a Vulkan driver: Mesa's software one (lavapipe) when the machine has no Vulkan ICD at all;
# - a shared build folder outside the clone, so every clone (and CI) reuses one build.

if ! compgen -G "/usr/share/vulkan/icd.d/*.json" >/dev/null && ! compgen -G "/etc/vulkan/icd.d/*.json" >/dev/null; then
    echo "grasp-gpu: no Vulkan driver found; installing Mesa's software Vulkan driver (mesa-vulkan-drivers)" >&2
    sudo_=""
    [ "$(id -u)" -eq 0 ] || sudo_="sudo"
    $sudo_ apt-get update -qq && $sudo_ apt-get install -y -qq mesa-vulkan-drivers >/dev/null
fi
command -v cargo >/dev/null || { echo "grasp-gpu: cargo not found; install Rust (rustup) first" >&2; exit 1; }
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/grasp-gpu/target}"
# Mesa's WSI complains on headless machines when this is unset; the engine needs no display.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"

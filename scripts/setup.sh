# Sourced by the other scripts: installs what a fresh machine lacks, once, and sets the environment.
# - a Vulkan driver: Mesa's software one (lavapipe) when the machine has no Vulkan ICD at all;
# - on Debian 12 without a GPU, that driver from bookworm-backports (Mesa 25), in place of Debian 12's
#   own Mesa 22.3: its lavapipe runs both sides of every `if` in a shader for all SIMD lanes, and its
#   storage accesses lane by lane, which made the engine's step 4 times as slow (README, Figures).
#   GRASP_GPU_KEEP_MESA=1 leaves an installed Mesa as it is;
# - a shared build folder outside the clone, so every clone (and CI) reuses one build.

grasp_gpu_apt() {
    local sudo_=""
    [ "$(id -u)" -eq 0 ] || sudo_="sudo"
    $sudo_ "$@"
}

# Debian 12 on a machine where lavapipe is what runs (no render node, no NVIDIA driver).
grasp_gpu_software_bookworm() {
    command -v apt-get >/dev/null && [ -r /etc/os-release ] && (. /etc/os-release && [ "${VERSION_CODENAME:-}" = bookworm ]) &&
        ! compgen -G "/dev/dri/renderD*" >/dev/null && ! compgen -G "/usr/share/vulkan/icd.d/nvidia*.json" >/dev/null &&
        ! compgen -G "/etc/vulkan/icd.d/nvidia*.json" >/dev/null
}

# The machine's own Debian archive (its mirror or proxy), read from the sources apt already uses:
# one-line `deb` entries, then deb822 `URIs:` fields, the security archive left out; Debian's
# address only where none is configured.
grasp_gpu_debian_uri() {
    local uri
    uri=$(grep -hsE '^deb[[:space:]]' /etc/apt/sources.list /etc/apt/sources.list.d/*.list | grep -v -- '-security' |
        awk '{ for (i = 2; i <= NF; i++) if ($i ~ /^[a-z+]+:\/\//) { print $i; exit } }' | head -n 1)
    [ -n "$uri" ] || uri=$(grep -hsiE '^URIs:' /etc/apt/sources.list.d/*.sources | grep -v -- '-security' | awk '{ print $2; exit }')
    echo "${uri:-http://deb.debian.org/debian}"
}

grasp_gpu_mesa_from_backports() {
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
        printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$(grasp_gpu_debian_uri)" |
            grasp_gpu_apt tee /etc/apt/sources.list.d/grasp-gpu-bookworm-backports.sources >/dev/null
    fi
    grasp_gpu_apt apt-get update -qq && grasp_gpu_apt env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
}

if ! compgen -G "/usr/share/vulkan/icd.d/*.json" >/dev/null && ! compgen -G "/etc/vulkan/icd.d/*.json" >/dev/null; then
    echo "grasp-gpu: no Vulkan driver found; installing Mesa's software Vulkan driver (mesa-vulkan-drivers)" >&2
    if ! { grasp_gpu_software_bookworm && grasp_gpu_mesa_from_backports; }; then
        grasp_gpu_apt apt-get update -qq && grasp_gpu_apt apt-get install -y -qq mesa-vulkan-drivers >/dev/null
    fi
elif [ -z "${GRASP_GPU_KEEP_MESA:-}" ] && grasp_gpu_software_bookworm &&
    dpkg --compare-versions "$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || echo 99)" lt 24; then
    echo "grasp-gpu: upgrading Mesa's software Vulkan driver from Debian 12's 22.3 to bookworm-backports' (4x the engine's speed; GRASP_GPU_KEEP_MESA=1 keeps it)" >&2
    grasp_gpu_mesa_from_backports || echo "grasp-gpu: could not upgrade mesa-vulkan-drivers; going on with the installed one" >&2
fi
# Distributed training's build and tests (`--features mpi`, docs/distributed.md): an MPI (MPICH, from the
# distribution) and libclang, with which rsmpi binds to it. Called by scripts/test and .ci/run only.
grasp_gpu_mpi() {
    { command -v mpiexec >/dev/null && command -v mpicc >/dev/null && ldconfig -p | grep -q 'libclang[-.0-9]*\.so'; } && return 0
    command -v apt-get >/dev/null || return 1
    echo "grasp-gpu: installing MPICH and libclang for the distributed tests (mpich libmpich-dev libclang-dev)" >&2
    grasp_gpu_apt apt-get update -qq && grasp_gpu_apt env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mpich libmpich-dev libclang-dev >/dev/null
}

command -v cargo >/dev/null || { echo "grasp-gpu: cargo not found; install Rust (rustup) first" >&2; exit 1; }
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/grasp-gpu/target}"
# The checkout being built: build.rs reruns when it changes (two clones, one target folder).
export GRASP_GPU_CHECKOUT="$(pwd -P)"
# Mesa's WSI complains on headless machines when this is unset; the engine needs no display.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"

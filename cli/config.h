#pragma once
// The typed configuration of a run, read from TOML (toml++) with --set overrides. Defaults live
// here, as default member values, and nowhere else. Unknown keys, wrong types and bad values are
// InputErrors naming file:line:column (or the --set flag), the value, and what is accepted.
//
// Keys (see docs/config.md):
//   [volume]            path | procedural = { dims, type }, format, dataset, mode, and for raw
//                       files type, dims, spacing, header_bytes, endian
//   [transfer_function] file | points = [[x, r, g, b, a], ...] | color + opacity, unit_distance
//   [camera]            position, look_at, up, fov_deg; [camera.orbit] frames, elevation_deg, axis
//   [image]             width, height, background
//   [decomposition]     block_size = [x, y, z], tile_size = [w, h], distribution, replication,
//                       replication_memory, balance
//   [render]            step (voxels), termination_alpha, opacity_threshold
//   [shading]           enabled, ambient, diffuse, specular, specular_power, light_direction
//   [composite]         tile_transfer, scheme
//   [optimize]          empty_blocks, empty_space, simd, opacity_culling, priority
//   [runtime]           threads (0 = all cores of the rank), io_threads, max_block_memory

#include "cli/volume_file.h"
#include "composite/compositor.h"
#include "composite/distribution.h"
#include "render/camera.h"
#include "render/math.h"
#include "render/shading.h"
#include "render/transfer_function.h"
#include "render/volume.h"

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace tessera::cli {

struct VolumeConfig {
    std::string path;  // a file; empty when procedural
    // A time series (--timesteps): volume.path as given, with its step field, and the step
    // `path` was made for. Empty and unset otherwise.
    std::string path_pattern;
    std::optional<std::int64_t> step;
    bool procedural = false;
    render::VolumeDesc desc;  // dims/type/spacing after reading the file name or keys
    std::int64_t header_bytes = 0;
    bool big_endian = false;
    VolumeFormat format = VolumeFormat::Raw;  // of `path`
    std::string dataset;  // HDF5 dataset path
    bool offline = false;  // volume.mode = "offline": blocks loaded on demand
    // The opened file, for formats with a header (they are read to learn dims, type, spacing).
    std::shared_ptr<render::VolumeSource> file;
};

struct Config {
    std::string source;  // the config file's path

    VolumeConfig volume;
    render::TransferFunction transfer_function;
    std::string transfer_function_file;  // as given, for the effective config

    render::Camera camera;
    std::optional<render::Orbit> orbit;

    int width = 1920;
    int height = 1080;
    std::array<float, 3> background{0.0f, 0.0f, 0.0f};

    render::Index3 block_size{64, 64, 64};
    bool block_size_set = false;  // given in the config (else a bricked file's own block size)
    int tile_width = 128;
    int tile_height = 128;
    composite::Distribution distribution = composite::Distribution::Contiguous;
    // decomposition.replication: ranks that hold each block in-situ; 0 = "auto" (as many as
    // replication_memory allows). decomposition.balance: move render work between holders.
    int replication = 0;
    std::int64_t replication_memory = std::int64_t(1) << 30;
    bool balance = true;
    bool balance_feedback = true;  // decomposition.balance_feedback
    bool tile_stealing = true;  // decomposition.tile_stealing
    bool split_heavy_tiles = true;  // decomposition.split_heavy_tiles
    // decomposition.node_shared_blocks: in memory, a node's ranks keep one copy of the blocks
    // they hold (composite/node_blocks.h).
    bool node_shared_blocks = true;

    double step_voxels = 0.5;
    double termination_alpha = 0.99;

    render::ShadingModel shading;  // [shading]

    bool one_sided_tiles = true;  // composite.tile_transfer = "one-sided" | "two-sided"
    // composite.scheme = "task" | "bsp-direct-send" | "bsp-binary-swap"
    composite::Scheme scheme = composite::Scheme::Task;

    bool empty_blocks = true;
    bool empty_space = true;
    bool simd = true;
    bool opacity_culling = true;
    bool priority = true;
    double opacity_threshold = 0.99;

    int threads = 0;
    int io_threads = 2;  // offline: threads that only read blocks
    std::int64_t max_block_memory = 0;  // offline: bytes of resident blocks per rank (0: no bound)

    // Ray step in world units: step_voxels times the smallest voxel spacing.
    double step_world() const;
};

// Reads `path` and applies `overrides` ("section.key=value", each value in TOML syntax, e.g.
// "decomposition.block_size=[64,64,64]" or "camera.fov_deg=45"). Relative file paths in the file
// are resolved against the file's directory, those given with --set against the working
// directory. With `step` (a time series, --timesteps), volume.path must hold a printf step field,
// which becomes the step; without it, a path with one is refused. Throws InputError for every
// problem, naming where it is.
Config load_config(const std::string& path, const std::vector<std::string>& overrides,
                   std::optional<std::int64_t> step = std::nullopt);

// The effective configuration as JSON text (every key, defaults included), for --stats.
std::string to_json(const Config& config);

// The volume the config names: procedural, the file opened with the config, or a raw file.
std::shared_ptr<render::VolumeSource> open_volume(const Config& config);

// The frame settings every frame of the config shares (the camera is set per frame).
composite::FrameSettings frame_settings(const Config& config);

}  // namespace tessera::cli

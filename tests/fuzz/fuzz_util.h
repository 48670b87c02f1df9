#pragma once
// What the fuzz targets share (docs/testing.md "Fuzzing"): the input written as a file in a
// directory of the process's own (the readers take paths), and a volume's blocks read the way a
// render reads them, within a bound on memory.
//
// A target catches only InputError (the refusal every reader and the config promise for
// bad input), or std::runtime_error where the interface says so (message decode). Anything else
// that escapes (std::bad_alloc, std::out_of_range from a number conversion, a failed
// TESSERA_CHECK) is a finding: libFuzzer reports the uncaught exception as a crash.

#include "render/block.h"
#include "render/block_layout.h"
#include "render/volume_source.h"

#include <unistd.h>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

namespace tessera::fuzz {

// $TMPDIR (or /tmp)/tessera-fuzz-<pid>, made on first use and removed at a normal exit (after a
// crash libFuzzer leaves it, with the input that crashed, which it also saves).
inline const std::string& work_dir() {
    // Never destroyed, so that the exit handler below can still read it.
    static const std::string* dir = [] {
        const char* tmp = std::getenv("TMPDIR");
        const std::filesystem::path d = std::filesystem::path(tmp && *tmp ? tmp : "/tmp") /
                                        ("tessera-fuzz-" + std::to_string(::getpid()));
        std::filesystem::create_directories(d);
        return new std::string(d.string());
    }();
    static const bool cleanup = [] {
        std::atexit([] {
            std::error_code ignored;
            std::filesystem::remove_all(*dir, ignored);
        });
        return true;
    }();
    (void)cleanup;
    return *dir;
}

// Writes `size` bytes to work_dir()/name, replacing it; returns the path.
inline std::string write_input(const std::string& name, const std::uint8_t* data,
                               std::size_t size) {
    const std::string path = work_dir() + "/" + name;
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    out.close();
    if (!out) std::abort();
    return path;
}

// The voxels a target reads per input at most (the readers' own checks bound what a file can
// claim; this bounds the time an input may take).
constexpr std::int64_t kMaxVoxelsRead = std::int64_t(1) << 22;

// Reads blocks of `source` as a render does (16^3 cells, ghosts included) while the voxels read
// stay under kMaxVoxelsRead, with the stored ranges a source may have, and checks that every
// block has voxels and macro ranges of the grid it states. (A stored range is the file's word:
// a file may lie about it, which is not a reader's crash.)
inline void read_blocks(const render::VolumeSource& source) {
    const render::VolumeDesc& desc = source.desc();
    if (desc.num_voxels() <= 0) std::abort();  // a reader must refuse empty or overflowing dims
    const render::BlockLayout layout(desc, {16, 16, 16});
    std::int64_t read = 0;
    for (const render::BlockExtent& extent : layout.extents()) {
        const render::Index3 d = extent.voxel_dims();
        read += d[0] * d[1] * d[2];
        if (read > kMaxVoxelsRead) break;
        (void)source.stored_range(extent);
        (void)source.stored_macro_ranges(extent);
        const render::BlockData block = source.load_block(extent);
        if (block.data == nullptr) std::abort();
        const auto& g = block.macro_grid;
        if (block.macro_ranges.size() != static_cast<std::size_t>(g[0] * g[1] * g[2])) std::abort();
    }
}

}  // namespace tessera::fuzz

#pragma once
// `tessera convert IN OUT.tsb [--block-size N | X,Y,Z] [...]`: writes a volume as Tessera's
// bricked format (or, for OUT.raw, as a plain raw copy: x fastest, little-endian, no header)
// (render/bricked_volume.h): blocks contiguous with their ghost voxels, one read per block,
// per-block value ranges in the header. IN is a volume file (raw, NRRD, NIfTI, HDF5, bricked) or a
// TOML config whose [volume] section (and decomposition.block_size) names it, procedural volumes
// included. Runs on one rank; reads and writes blocks in parallel.

#include <cstdint>
#include <string>
#include <vector>

namespace tessera::cli {

struct ConvertOptions {
    std::string input;
    std::string output;
    std::vector<std::int64_t> block_size;  // empty: the config's, or 64^3
    std::vector<std::int64_t> dims;  // raw input without an Open SciVis name
    std::vector<double> spacing;  // raw input: world distance between voxel centres (X,Y,Z)
    std::string type;  // raw input: uint8, uint16 or float32
    std::string format;  // empty: from the input's name
    std::string dataset;  // HDF5 input
    std::vector<std::string> sets;  // --set, for a TOML input
    int threads = 0;  // 0: all cores
};

// Throws InputError for bad input (naming the flag, file or key and the value).
void run_convert(const ConvertOptions& options, int num_ranks);

}  // namespace tessera::cli

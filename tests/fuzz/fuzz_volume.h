#pragma once
// The body of the volume-file fuzz targets: the input becomes a file of the format's extension
// next to a small companion data file (data.raw: 64 KiB, for detached headers that name one),
// the reader opens it and blocks are read (fuzz_util.h). A file is either read or refused with
// InputError.

#include "runtime/input_error.h"
#include "tests/fuzz/fuzz_util.h"

#include <memory>
#include <string>
#include <vector>

namespace tessera::fuzz {

template <typename Open>
int fuzz_volume_file(const std::uint8_t* data, std::size_t size, const std::string& name,
                     Open open) {
    static const bool companion = [] {
        std::vector<std::uint8_t> bytes(65536);
        for (std::size_t i = 0; i < bytes.size(); ++i)
            bytes[i] = static_cast<std::uint8_t>((i * 2654435761u) >> 13);
        write_input("data.raw", bytes.data(), bytes.size());
        return true;
    }();
    (void)companion;
    const std::string path = write_input(name, data, size);
    try {
        const std::shared_ptr<render::VolumeSource> source = open(path);
        read_blocks(*source);
    } catch (const InputError&) {
    }
    return 0;
}

}  // namespace tessera::fuzz

#include "render/raw_volume.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>

using namespace tessera;
using namespace tessera::render;

namespace {
std::string temp_path(const std::string& name) {
    return (std::filesystem::temp_directory_path() / name).string();
}
void write_bytes(const std::string& path, const std::vector<std::uint8_t>& bytes) {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(bytes.data()),
              static_cast<std::streamsize>(bytes.size()));
}
}  // namespace

TEST_CASE("dims and type are parsed from an Open SciVis file name", "[render][raw_volume]") {
    auto name = parse_raw_name("/data/ch2better_301x370x316_uint8.raw");
    REQUIRE(name);
    CHECK(name->dims == Index3{301, 370, 316});
    CHECK(name->type == ScalarType::UInt8);
    CHECK_FALSE(parse_raw_name("volume.raw"));
}

TEST_CASE("a block read from a raw file holds the file's voxels, ghosts included",
          "[render][raw_volume]") {
    const std::string path = temp_path("tessera_test_9x7x5_uint16.raw");
    std::vector<std::uint8_t> bytes(9 * 7 * 5 * 2);
    for (size_t i = 0; i < bytes.size() / 2; ++i) {
        bytes[2 * i] = static_cast<std::uint8_t>(i & 0xff);
        bytes[2 * i + 1] = static_cast<std::uint8_t>(i >> 8);
    }
    write_bytes(path, bytes);
    RawVolume volume(path, {{9, 7, 5}, {1, 1, 1}, ScalarType::UInt16});
    BlockLayout layout(volume.desc(), {3, 4, 2});
    for (const BlockExtent& e : layout.extents()) {
        BlockData b = volume.load_block(e);
        const auto* v = reinterpret_cast<const std::uint16_t*>(b.data);
        Index3 d = e.voxel_dims();
        for (std::int64_t k = 0; k < d[2]; ++k)
            for (std::int64_t j = 0; j < d[1]; ++j)
                for (std::int64_t i = 0; i < d[0]; ++i) {
                    auto g =
                        (e.voxel_lo[0] + i) + 9 * ((e.voxel_lo[1] + j) + 7 * (e.voxel_lo[2] + k));
                    REQUIRE(v[i + d[0] * (j + d[1] * k)] == g);
                }
    }
    std::remove(path.c_str());
}

TEST_CASE("a raw file whose size does not match dims x type is rejected naming the file and sizes",
          "[render][raw_volume]") {
    const std::string path = temp_path("tessera_test_short.raw");
    write_bytes(path, std::vector<std::uint8_t>(100));
    try {
        RawVolume volume(path, {{5, 5, 5}, {1, 1, 1}, ScalarType::UInt8});
        FAIL("no exception");
    } catch (const InputError& e) {
        CHECK_THAT(e.what(), Catch::Contains(path) && Catch::Contains("100 bytes") &&
                                 Catch::Contains("expected 125"));
    }
    std::remove(path.c_str());
}

TEST_CASE("a missing file and a directory are rejected naming the path", "[render][raw_volume]") {
    CHECK_THROWS_WITH(
        RawVolume("/nonexistent/v_2x2x2_uint8.raw", {{2, 2, 2}, {1, 1, 1}, ScalarType::UInt8}),
        Catch::Contains("/nonexistent/v_2x2x2_uint8.raw") && Catch::Contains("cannot open"));
    CHECK_THROWS_WITH(RawVolume(std::filesystem::temp_directory_path().string(),
                                {{2, 2, 2}, {1, 1, 1}, ScalarType::UInt8}),
                      Catch::Contains("is a directory"));
}

// The bricked format (render/bricked_volume.h): a round trip keeps every voxel and range, any
// other decomposition reads correctly, and damaged files are rejected naming the file and field.

#include "render/bricked_volume.h"
#include "render/procedural_volume.h"
#include "runtime/input_error.h"

#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

using namespace tessera;
using namespace tessera::render;

namespace {

std::string temp_path(const std::string& name) {
    return (std::filesystem::temp_directory_path() / name).string();
}

void write_copy(const VolumeSource& source, Index3 block_size, const std::string& path) {
    BrickedWriter writer(path, source.desc(), block_size);
    for (const BlockExtent& e : writer.layout().extents()) writer.write_block(source.load_block(e));
    writer.commit();
}

bool same_voxels(const BlockData& a, const BlockData& b) {
    const Index3 d = a.extent.voxel_dims();
    const size_t bytes = static_cast<size_t>(d[0] * d[1] * d[2]) * scalar_size(a.type);
    return a.extent.voxel_lo == b.extent.voxel_lo && a.extent.voxel_hi == b.extent.voxel_hi &&
           std::memcmp(a.data, b.data, bytes) == 0;
}

std::string message_of(const std::string& path) {
    try {
        BrickedVolume volume(path);
    } catch (const InputError& e) {
        return e.what();
    }
    return "no exception";
}

std::vector<char> read_all(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

void write_all(const std::string& path, const std::vector<char>& bytes) {
    std::ofstream out(path, std::ios::binary);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

TEST_CASE(
    "a bricked copy holds every block's voxels and value ranges, and reads each block with its own "
    "extent",
    "[render][bricked_volume]") {
    const ScalarType type = GENERATE(ScalarType::UInt8, ScalarType::UInt16, ScalarType::Float32);
    ProceduralVolume volume({{41, 33, 29}, {1, 0.5, 2}, type});
    const std::string path = temp_path("tessera_bricked_roundtrip.tsb");
    write_copy(volume, {16, 8, 13}, path);
    BrickedVolume bricked(path);
    CHECK(bricked.desc().dims == volume.desc().dims);
    CHECK(bricked.desc().spacing.y == 0.5);
    CHECK(bricked.desc().type == type);
    CHECK(bricked.block_size() == Index3{16, 8, 13});
    BlockLayout layout(volume.desc(), {16, 8, 13});
    for (const BlockExtent& e : layout.extents()) {
        CAPTURE(e.id);
        BlockData a = volume.load_block(e);
        BlockData b = bricked.load_block(e);
        REQUIRE(same_voxels(a, b));
        auto stored = bricked.stored_range(e);
        REQUIRE(stored);
        CHECK(stored->min == a.range.min);
        CHECK(stored->max == a.range.max);
        CHECK(b.range.min == a.range.min);
        CHECK(b.range.max == a.range.max);
        // The macro ranges come from the file, not from a pass over the voxels: the same values.
        REQUIRE(b.macro_grid == a.macro_grid);
        REQUIRE(b.macro_ranges.size() == a.macro_ranges.size());
        for (size_t m = 0; m < a.macro_ranges.size(); ++m) {
            REQUIRE(b.macro_ranges[m].min == a.macro_ranges[m].min);
            REQUIRE(b.macro_ranges[m].max == a.macro_ranges[m].max);
        }
    }
    std::remove(path.c_str());
}

TEST_CASE("a bricked file read with another block size gives the same voxels but no stored ranges",
          "[render][bricked_volume]") {
    ProceduralVolume volume({{41, 33, 29}, {1, 1, 1}, ScalarType::UInt8});
    const std::string path = temp_path("tessera_bricked_other.tsb");
    write_copy(volume, {16, 16, 16}, path);
    BrickedVolume bricked(path);
    for (Index3 bs : {Index3{7, 9, 5}, Index3{40, 40, 40}, Index3{16, 16, 8}}) {
        BlockLayout layout(volume.desc(), bs);
        for (const BlockExtent& e : layout.extents()) {
            CAPTURE(bs[0], bs[1], bs[2], e.id);
            REQUIRE(same_voxels(volume.load_block(e), bricked.load_block(e)));
            CHECK_FALSE(bricked.stored_range(e));
        }
    }
    std::remove(path.c_str());
}

TEST_CASE("an uncommitted bricked writer leaves no file under the final name",
          "[render][bricked_volume]") {
    ProceduralVolume volume({{9, 9, 9}, {1, 1, 1}, ScalarType::UInt8});
    const std::string path = temp_path("tessera_bricked_partial.tsb");
    std::remove(path.c_str());
    {
        BrickedWriter writer(path, volume.desc(), {4, 4, 4});
        writer.write_block(volume.load_block(writer.layout().extent(0)));
    }
    CHECK_FALSE(std::filesystem::exists(path));
    CHECK_FALSE(std::filesystem::exists(path + ".tmp." + std::to_string(::getpid())));
}

TEST_CASE("damaged or foreign bricked files are rejected naming the file and what is wrong",
          "[render][bricked_volume]") {
    ProceduralVolume volume({{20, 18, 16}, {1, 1, 1}, ScalarType::UInt16});
    const std::string good = temp_path("tessera_bricked_good.tsb");
    write_copy(volume, {8, 8, 8}, good);
    const std::vector<char> bytes = read_all(good);
    const std::string bad = temp_path("tessera_bricked_bad.tsb");

    SECTION("missing file") {
        const std::string m = message_of(temp_path("tessera_no_such_file.tsb"));
        CHECK(m.find("tessera_no_such_file.tsb: cannot open") != std::string::npos);
    }
    SECTION("a directory") {
        const std::string m = message_of(std::filesystem::temp_directory_path().string());
        CHECK(m.find("is a directory") != std::string::npos);
    }
    SECTION("truncated data") {
        write_all(bad, std::vector<char>(bytes.begin(), bytes.end() - 100));
        const std::string m = message_of(bad);
        CAPTURE(m);
        CHECK(m.find(bad) == 0);
        CHECK(m.find("truncated") != std::string::npos);
        CHECK(m.find(std::to_string(bytes.size() - 100) + " bytes") != std::string::npos);
    }
    SECTION("not a bricked file") {
        std::vector<char> b = bytes;
        std::memcpy(b.data(), "NRRD0004", 8);
        write_all(bad, b);
        CHECK(message_of(bad).find("not a Tessera bricked volume") != std::string::npos);
    }
    SECTION("an unknown version") {
        std::vector<char> b = bytes;
        b[8] = 7;
        write_all(bad, b);
        CHECK(message_of(bad).find("version 7") != std::string::npos);
    }
    SECTION("an unsupported scalar type") {
        std::vector<char> b = bytes;
        b[12] = 9;
        write_all(bad, b);
        CHECK(message_of(bad).find("scalar type code 9") != std::string::npos);
    }
    SECTION("dims that do not match the block table") {
        std::vector<char> b = bytes;
        const std::int64_t dims_x = 100;
        std::memcpy(b.data() + 16, &dims_x, 8);
        write_all(bad, b);
        const std::string m = message_of(bad);
        CAPTURE(m);
        CHECK(m.find("blocks") != std::string::npos);
        CHECK(m.find("100x18x16") != std::string::npos);
    }
    SECTION("a header shorter than its fields") {
        write_all(bad, std::vector<char>(bytes.begin(), bytes.begin() + 50));
        CHECK(message_of(bad).find("50 bytes; too short") != std::string::npos);
    }
    std::remove(bad.c_str());
    std::remove(good.c_str());
}

// The in-situ API (composite/in_situ.h) under real MPI: run by ctest as mpirun -np 1 and -np 2.
// Bad hand-overs are input errors naming the block; a frame of handed-over memory equals the
// frame of the same volume rendered from Tessera's own blocks, and a frame handed back is written
// into.

#include "composite/in_situ.h"
#include "render/procedural_volume.h"
#include "runtime/input_error.h"

#include <mpi.h>
#include <catch2/catch.hpp>

#include <algorithm>
#include <cstring>

using namespace tessera;
using namespace tessera::composite;

namespace {

const render::VolumeDesc kVolume{{40, 36, 48}, {1, 1, 1}, render::ScalarType::UInt8};

// The procedural volume as whole-volume memory, the way an application might hold it.
std::vector<std::uint8_t> whole_volume() {
    render::ProceduralVolume source(kVolume);
    render::BlockLayout one(kVolume, {1 << 20, 1 << 20, 1 << 20});
    render::BlockData all = source.load_block(one.extent(0));
    return std::vector<std::uint8_t>(
        reinterpret_cast<const std::uint8_t*>(all.data),
        reinterpret_cast<const std::uint8_t*>(all.data) + kVolume.size_bytes());
}

std::string error_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const InputError& e) {
        return e.what();
    }
    return "(no error)";
}

FrameSettings scene(const InSituRenderer& r) {
    FrameSettings s = r.default_settings();
    s.width = 96;
    s.height = 72;
    s.tile_width = 32;
    s.tile_height = 32;
    s.transfer_function.color = {{0, 0.1, 0.2, 0.9}, {140, 1.0, 0.8, 0.2}, {255, 1.0, 0.2, 0.1}};
    s.transfer_function.opacity = {{0, 0}, {12, 0}, {140, 0.3}, {255, 0.9}};
    return s;
}

}  // namespace

TEST_CASE("bad hand-overs are input errors naming the block", "[composite][in_situ]") {
    InSituRenderer r(0, kVolume, {16, 16, 16}, {1});
    std::vector<std::uint8_t> memory = whole_volume();
    const render::Index3 all{40, 36, 48};
    CHECK_THAT(error_of([&] {
                   r.set_blocks({{99, memory.data(), {0, 0, 0}, all}});
               }),
               Catch::Contains("AppBlock id 99 outside the layout's 27 blocks"));
    CHECK_THAT(
        error_of([&] {
            r.set_blocks({{1, memory.data(), {0, 0, 0}, all}, {1, memory.data(), {0, 0, 0}, all}});
        }),
        Catch::Contains("AppBlock 1 given twice"));
    CHECK_THAT(error_of([&] {
                   r.set_blocks({{2, nullptr, {0, 0, 0}, all}});
               }),
               Catch::Contains("AppBlock 2: data is null"));
    CHECK_THAT(error_of([&] {
                   r.set_blocks({{13, memory.data(), {16, 16, 16}, {16, 16, 16}}});
               }),
               Catch::Contains("AppBlock 13: the array [16, 16, 16] + [16, 16, 16] does not "
                               "contain the block's voxels "
                               "[15, 15, 15] .. [34, 34, 34)"));
    // No rank hands over anything: every block lacks an owner (collective, same error everywhere).
    r.set_blocks({});
    CHECK_THAT(error_of([&] { r.render(scene(r)); }),
               Catch::Contains("block 0 (grid coordinate [0, 0, 0]) was handed over by no rank"));
}

TEST_CASE("a block handed over by two ranks is an error on every rank", "[composite][in_situ]") {
    InSituRenderer r(0, kVolume, {16, 16, 16}, {1});
    if (r.num_ranks() < 2) return;
    std::vector<std::uint8_t> memory = whole_volume();
    std::vector<AppBlock> blocks;
    for (std::int32_t id = 0; id < r.layout().num_blocks(); ++id) {
        if (id % r.num_ranks() == r.rank() || id == 5)
            blocks.push_back({id, memory.data(), {0, 0, 0}, {40, 36, 48}});
    }
    r.set_blocks(blocks);
    CHECK_THAT(error_of([&] { r.render(scene(r)); }),
               Catch::Contains("block 5 was handed over by rank"));
}

TEST_CASE(
    "a frame of handed-over memory equals the frame of Tessera's own blocks, zero-copy or copied",
    "[composite][in_situ]") {
    const std::vector<std::uint8_t> memory = whole_volume();
    InSituRenderer r(0, kVolume, {16, 16, 16}, {1});
    const FrameSettings s = scene(r);
    // Copied: every rank's arrays are the whole volume; round-robin ownership.
    std::vector<AppBlock> copied;
    for (std::int32_t id = 0; id < r.layout().num_blocks(); ++id) {
        if (id % r.num_ranks() == r.rank())
            copied.push_back({id, memory.data(), {0, 0, 0}, {40, 36, 48}});
    }
    r.set_blocks(copied);
    FrameResult a = r.render(s);
    // Zero-copy: each block's own voxel box, padded arrays (16 spare bytes).
    std::vector<std::vector<std::uint8_t>> own;
    std::vector<AppBlock> exact;
    render::ProceduralVolume source(kVolume);
    for (std::int32_t id = 0; id < r.layout().num_blocks(); ++id) {
        if (id % r.num_ranks() != r.rank()) continue;
        const render::BlockExtent& e = r.layout().extent(id);
        render::BlockData b = source.load_block(e);
        const auto n =
            static_cast<size_t>(e.voxel_dims()[0] * e.voxel_dims()[1] * e.voxel_dims()[2]);
        own.emplace_back(n + 16);
        std::memcpy(own.back().data(), b.data, n);
        exact.push_back({id, own.back().data(), e.voxel_lo, e.voxel_dims(), true});
    }
    r.set_blocks(exact);
    FrameResult b = r.render(s);
    FrameResult c = r.render_async(s).get();
    // A frame handed back is written into: the same buffer (marked by a capacity no new frame
    // buffer has, which a freed and reallocated one would not keep), the same pixels (its old
    // ones scribbled over first, so that a tile not written would show).
    std::vector<float> back = c.rgba;
    back.reserve(back.size() + 16);
    std::fill(back.begin(), back.end(), 0.5f);
    const float* pages = back.data();
    const size_t capacity = back.capacity();
    r.recycle(std::move(back));
    FrameResult d = r.render(s);
    if (r.is_output_rank()) {
        REQUIRE(a.rgba.size() == 96u * 72u * 4u);
        CHECK(a.rgba == b.rgba);
        CHECK(a.rgba == c.rgba);
        CHECK(d.rgba.data() == pages);
        CHECK(d.rgba.capacity() == capacity);
        CHECK(capacity > d.rgba.size());
        CHECK(a.rgba == d.rgba);
        std::int64_t lit = 0;
        for (std::uint8_t v : to_rgb8(a.rgba)) lit += v > 8;
        CHECK(lit > 500);  // the picture is not empty
    } else {
        CHECK(a.rgba.empty());
    }
}

TEST_CASE("renderers on sub-communicators render independently and give the frame of the whole",
          "[composite][in_situ]") {
    int world_rank = 0, world_size = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &world_rank);
    MPI_Comm_size(MPI_COMM_WORLD, &world_size);
    // Two groups (even and odd world ranks), each rendering the whole volume on its own.
    MPI_Comm sub;
    MPI_Comm_split(MPI_COMM_WORLD, world_rank % 2, world_rank, &sub);
    const std::vector<std::uint8_t> memory = whole_volume();
    std::vector<float> sub_frame;
    {
        InSituRenderer r(MPI_Comm_c2f(sub), kVolume, {16, 16, 16}, {1});
        std::vector<AppBlock> blocks;
        for (std::int32_t id = 0; id < r.layout().num_blocks(); ++id) {
            if (id % r.num_ranks() == r.rank())
                blocks.push_back({id, memory.data(), {0, 0, 0}, {40, 36, 48}});
        }
        r.set_blocks(blocks);
        FrameResult f = r.render(scene(r));
        if (r.is_output_rank()) sub_frame = f.rgba;
    }
    MPI_Comm_free(&sub);
    // The same frame on one rank of the world communicator's renderer.
    InSituRenderer whole(0, kVolume, {16, 16, 16}, {1});
    std::vector<AppBlock> mine;
    for (std::int32_t id = 0; id < whole.layout().num_blocks(); ++id) {
        if (id % whole.num_ranks() == whole.rank())
            mine.push_back({id, memory.data(), {0, 0, 0}, {40, 36, 48}});
    }
    whole.set_blocks(mine);
    FrameResult w = whole.render(scene(whole));
    // World rank 0 is the output rank of both the world and the even group; world rank 1 that
    // of the odd group: send its frame to 0 to compare.
    if (world_size > 1) {
        if (world_rank == 1) {
            MPI_Send(sub_frame.data(), static_cast<int>(sub_frame.size()), MPI_FLOAT, 0, 77,
                     MPI_COMM_WORLD);
        } else if (world_rank == 0) {
            std::vector<float> odd(w.rgba.size());
            MPI_Recv(odd.data(), static_cast<int>(odd.size()), MPI_FLOAT, 1, 77, MPI_COMM_WORLD,
                     MPI_STATUS_IGNORE);
            CHECK(odd == w.rgba);
        }
    }
    if (world_rank == 0) CHECK(sub_frame == w.rgba);
}

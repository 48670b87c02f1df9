#include "composite/message.h"

#include <catch2/catch.hpp>

#include <cstring>

using namespace tessera::composite;

TEST_CASE("a message survives encoding and decoding", "[composite][message]") {
    tessera::render::PartialImage image({5, 6, 9, 8});
    for (size_t i = 0; i < image.rgba.size(); ++i) image.rgba[i] = float(i) * 0.5f;
    Message m = Message::continuation(3, 17, {4}, image);
    m.source_rank = 1;
    auto bytes = encode(m);
    CHECK(bytes.size() == encoded_size(m));
    Message d = decode(bytes.data(), bytes.size(), 1);
    CHECK(d.kind == m.kind);
    CHECK(d.frame == 3);
    CHECK(d.tile == 17);
    CHECK(d.block().position == 4);
    CHECK(d.source_rank == 1);
    CHECK(d.image.rect == m.image.rect);
    CHECK(d.image.rgba == m.image.rgba);
}

TEST_CASE("every kind keeps its own address through encoding", "[composite][message]") {
    const tessera::render::PartialImage image({1, 2, 4, 3});
    const auto round_trip = [](const Message& m) {
        const auto bytes = encode(m);
        CHECK(bytes.size() == encoded_size(m));
        Message d = decode(bytes.data(), bytes.size(), 0);
        CHECK(d.kind == m.kind);
        CHECK(d.address.index() == m.address.index());
        return d;
    };
    CHECK(round_trip(Message::cancel(1, 2, {3, 7})).positions().first == 3);
    CHECK(round_trip(Message::cancel(1, 2, {3, 7})).positions().last == 7);
    CHECK(round_trip(Message::block_image(1, 2, {5}, image)).block().position == 5);
    const Message swap = round_trip(Message::swap_piece(1, 2, {6, 3}, image));
    CHECK(swap.swap().participant == 6);
    CHECK(swap.swap().round == 3);
    const Message tile = round_trip(Message::tile_image(1, 2, image));
    CHECK(std::holds_alternative<std::monostate>(tile.address));
    CHECK(tile.image.rgba == image.rgba);
    // Cancel and TilePlaced carry no pixels: the header alone.
    CHECK(encoded_size(Message::cancel(1, 2, {0, 1})) ==
          encoded_size(Message::tile_image(1, 2, {})));
}

TEST_CASE("a truncated or corrupt message is rejected naming the peer", "[composite][message]") {
    Message m = Message::tile_image(0, 0, tessera::render::PartialImage({0, 0, 3, 3}));
    auto bytes = encode(m);
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size() - 4, 5), Catch::Contains("rank 5"));
    CHECK_THROWS_WITH(decode(bytes.data(), 10, 2), Catch::Contains("rank 2"));
    bytes[0] = std::byte{0};
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size(), 3), Catch::Contains("bad header"));
}

TEST_CASE("a header whose rect overflows int arithmetic is rejected (found by fuzzing)",
          "[composite][message]") {
    // x0 = -2147483586, x1 = 131072: x1 - x0 overflowed int in Rect::width before the size check
    // (tests/fuzz/regressions/message). Negative pixel coordinates, and widths whose byte count
    // overflows 64 bits, are refused as a bad rect.
    Message m = Message::swap_piece(0, 0, {0, 1}, tessera::render::PartialImage({0, 0, 1, 1}));
    auto bytes = encode(m);
    auto put = [&](std::size_t field, std::int32_t v) {
        std::memcpy(bytes.data() + 4 * field, &v, 4);
    };
    put(7,
        -2147483586);  // x0 (fields: magic, kind, frame, tile, a, b, source rank, x0, y0, x1, y1)
    put(9, 131072);
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size(), 4),
                      Catch::Contains("rank 4") && Catch::Contains("bad rect"));
    put(7, 0);
    put(9, 2147483647);
    put(10, 2147483647);  // 2^31 x 2^31 pixels x 16 bytes: past 64 bits
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size(), 4), Catch::Contains("bad rect"));
}

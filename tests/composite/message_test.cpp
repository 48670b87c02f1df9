#include "composite/message.h"

#include <catch2/catch.hpp>

using namespace tessera::composite;

TEST_CASE("a message survives encoding and decoding", "[composite][message]") {
    Message m;
    m.kind = MessageKind::Composite;
    m.frame = 3, m.tile = 17, m.position = 4, m.step = 2, m.source_rank = 1;
    m.image = tessera::render::PartialImage({5, 6, 9, 8});
    for (size_t i = 0; i < m.image.rgba.size(); ++i) m.image.rgba[i] = float(i) * 0.5f;
    auto bytes = encode(m);
    Message d = decode(bytes.data(), bytes.size(), 1);
    CHECK(d.kind == m.kind);
    CHECK(d.frame == 3);
    CHECK(d.tile == 17);
    CHECK(d.position == 4);
    CHECK(d.step == 2);
    CHECK(d.image.rect == m.image.rect);
    CHECK(d.image.rgba == m.image.rgba);
}

TEST_CASE("a truncated or corrupt message is rejected naming the peer", "[composite][message]") {
    Message m;
    m.image = tessera::render::PartialImage({0, 0, 3, 3});
    auto bytes = encode(m);
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size() - 4, 5), Catch::Contains("rank 5"));
    CHECK_THROWS_WITH(decode(bytes.data(), 10, 2), Catch::Contains("rank 2"));
    bytes[0] = std::byte{0};
    CHECK_THROWS_WITH(decode(bytes.data(), bytes.size(), 3), Catch::Contains("bad header"));
}

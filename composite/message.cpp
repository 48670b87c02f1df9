#include "composite/message.h"

#include "runtime/check.h"

#include <fmt/format.h>

#include <cstring>
#include <stdexcept>

namespace tessera::composite {
namespace {

struct Header {
    std::uint32_t magic;
    std::uint32_t kind;
    std::int32_t frame, tile, a, b, source_rank;  // a, b: the address (see pack)
    std::int32_t x0, y0, x1, y1;
};
constexpr std::uint32_t kMagic = 0x54455353;  // "TESS"
constexpr std::uint32_t kLastKind = static_cast<std::uint32_t>(MessageKind::SwapPiece);

// The address of `m` as the header's two integers, checked against its kind.
std::pair<std::int32_t, std::int32_t> pack(const Message& m) {
    switch (m.kind) {
        case MessageKind::Continue:
            return {m.block().position, 0};
        case MessageKind::Cancel:
            return {m.positions().first, m.positions().last};
        case MessageKind::BlockImage:
            return {m.block().position, 0};
        case MessageKind::SwapPiece:
            return {m.swap().participant, m.swap().round};
        case MessageKind::Tile:
        case MessageKind::TilePlaced:
            TESSERA_CHECK(std::holds_alternative<std::monostate>(m.address),
                          "a {} message with an address", static_cast<int>(m.kind));
            return {0, 0};
    }
    return {0, 0};
}

void unpack(Message& m, std::int32_t a, std::int32_t b) {
    switch (m.kind) {
        case MessageKind::Continue:
            m.address = BlockAddress{a};
            break;
        case MessageKind::Cancel:
            m.address = PositionSpan{a, b};
            break;
        case MessageKind::BlockImage:
            m.address = BlockAddress{a};
            break;
        case MessageKind::SwapPiece:
            m.address = SwapAddress{a, b};
            break;
        case MessageKind::Tile:
        case MessageKind::TilePlaced:
            m.address = std::monostate{};
            break;
    }
}

Message make(MessageKind kind, int frame, int tile, render::PartialImage image) {
    Message m;
    m.kind = kind;
    m.frame = frame;
    m.tile = tile;
    m.image = std::move(image);
    return m;
}

}  // namespace

Message Message::continuation(int frame, int tile, BlockAddress at, render::PartialImage rays) {
    Message m = make(MessageKind::Continue, frame, tile, std::move(rays));
    m.address = at;
    return m;
}

Message Message::tile_image(int frame, int tile, render::PartialImage image) {
    return make(MessageKind::Tile, frame, tile, std::move(image));
}

Message Message::cancel(int frame, int tile, PositionSpan positions) {
    Message m = make(MessageKind::Cancel, frame, tile, {});
    m.address = positions;
    return m;
}

Message Message::block_image(int frame, int tile, BlockAddress block, render::PartialImage image) {
    Message m = make(MessageKind::BlockImage, frame, tile, std::move(image));
    m.address = block;
    return m;
}

Message Message::swap_piece(int frame, int tile, SwapAddress to, render::PartialImage image) {
    Message m = make(MessageKind::SwapPiece, frame, tile, std::move(image));
    m.address = to;
    return m;
}

bool carries_pixels(MessageKind kind) {
    return kind != MessageKind::TilePlaced && kind != MessageKind::Cancel;
}

std::size_t encoded_size(const Message& m) {
    return sizeof(Header) + (carries_pixels(m.kind) ? m.image.rgba.size() * sizeof(float) : 0);
}

std::vector<std::byte> encode(const Message& m) {
    const auto [a, b] = pack(m);
    const render::Rect& r = m.image.rect;
    const Header h{kMagic,
                   static_cast<std::uint32_t>(m.kind),
                   m.frame,
                   m.tile,
                   a,
                   b,
                   m.source_rank,
                   r.x0,
                   r.y0,
                   r.x1,
                   r.y1};
    const size_t pixel_bytes = carries_pixels(m.kind) ? m.image.rgba.size() * sizeof(float) : 0;
    std::vector<std::byte> bytes(sizeof(Header) + pixel_bytes);
    std::memcpy(bytes.data(), &h, sizeof(Header));
    if (pixel_bytes) std::memcpy(bytes.data() + sizeof(Header), m.image.rgba.data(), pixel_bytes);
    return bytes;
}

Message decode(const std::byte* data, std::size_t size, int peer) {
    if (size < sizeof(Header)) {
        throw std::runtime_error(
            fmt::format("message from rank {} has {} bytes; expected at least a {}-byte header",
                        peer, size, sizeof(Header)));
    }
    Header h;
    std::memcpy(&h, data, sizeof(Header));
    if (h.magic != kMagic || h.kind < 1 || h.kind > kLastKind) {
        throw std::runtime_error(fmt::format(
            "message from rank {} has a bad header (magic {:#x}, kind {})", peer, h.magic, h.kind));
    }
    Message m;
    m.kind = static_cast<MessageKind>(h.kind);
    m.frame = h.frame, m.tile = h.tile;
    m.source_rank = h.source_rank;
    unpack(m, h.a, h.b);
    const render::Rect rect{h.x0, h.y0, h.x1, h.y1};
    const bool pixels = carries_pixels(m.kind);
    // Pixel coordinates are not negative, and the pixels must fit in the buffer: checked in
    // 64 bits before Rect's int arithmetic sees them (a corrupt header can hold any integers).
    const bool valid_rect = h.x0 >= 0 && h.y0 >= 0 && h.x1 >= h.x0 && h.y1 >= h.y0;
    std::uint64_t pixel_bytes = 0;
    const bool fits =
        valid_rect &&
        !__builtin_mul_overflow(std::uint64_t(h.x1 - h.x0), std::uint64_t(h.y1 - h.y0),
                                &pixel_bytes) &&
        !__builtin_mul_overflow(pixel_bytes, std::uint64_t(4 * sizeof(float)), &pixel_bytes);
    if (!fits) {
        throw std::runtime_error(fmt::format(
            "message from rank {} (frame {}, tile {}) has a bad rect [{},{})x[{},{}); expected "
            "0 <= x0 <= x1 and 0 <= y0 <= y1",
            peer, h.frame, h.tile, h.x0, h.x1, h.y0, h.y1));
    }
    const std::uint64_t expected = sizeof(Header) + (pixels ? pixel_bytes : 0);
    if (size != expected) {
        throw std::runtime_error(fmt::format(
            "message from rank {} (frame {}, tile {}) has {} bytes for rect {}; expected {}", peer,
            h.frame, h.tile, size, rect, expected));
    }
    if (!pixels) {
        m.image.rect = rect;
        return m;
    }
    m.image = render::PartialImage(rect);
    if (!m.image.rgba.empty()) {
        std::memcpy(m.image.rgba.data(), data + sizeof(Header),
                    m.image.rgba.size() * sizeof(float));
    }
    return m;
}

}  // namespace tessera::composite

#include "composite/message.h"

#include <fmt/format.h>

#include <cstring>
#include <stdexcept>

namespace tessera::composite {
namespace {

struct Header {
    std::uint32_t magic;
    std::uint32_t kind;
    std::int32_t frame, tile, position, step, source_rank;
    std::int32_t x0, y0, x1, y1;
};
constexpr std::uint32_t kMagic = 0x54455353;  // "TESS"

}  // namespace

std::size_t encoded_size(const Message& m) {
    return sizeof(Header) + ((m.kind == MessageKind::TilePlaced || m.kind == MessageKind::Cancel)
                                 ? 0
                                 : m.image.rgba.size() * sizeof(float));
}

std::vector<std::byte> encode(const Message& m) {
    Header h{kMagic,          static_cast<std::uint32_t>(m.kind),
             m.frame,         m.tile,
             m.position,      m.step,
             m.source_rank,   m.image.rect.x0,
             m.image.rect.y0, m.image.rect.x1,
             m.image.rect.y1};
    const size_t pixel_bytes = (m.kind == MessageKind::TilePlaced || m.kind == MessageKind::Cancel)
                                   ? 0
                                   : m.image.rgba.size() * sizeof(float);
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
    if (h.magic != kMagic || (h.kind < 1 || h.kind > 4)) {
        throw std::runtime_error(
            fmt::format("message from rank {} has a bad header (magic {:#x}, "
                        "kind {})",
                        peer, h.magic, h.kind));
    }
    Message m;
    m.kind = static_cast<MessageKind>(h.kind);
    m.frame = h.frame, m.tile = h.tile, m.position = h.position, m.step = h.step;
    m.source_rank = h.source_rank;
    render::Rect rect{h.x0, h.y0, h.x1, h.y1};
    const bool placed = m.kind == MessageKind::TilePlaced || m.kind == MessageKind::Cancel;
    const std::size_t expected =
        sizeof(Header) + (placed ? 0 : static_cast<size_t>(rect.area()) * 4 * sizeof(float));
    if (h.x1 < h.x0 || h.y1 < h.y0 || size != expected) {
        throw std::runtime_error(fmt::format(
            "message from rank {} (frame {}, tile {}) has {} bytes for rect {}; expected {}", peer,
            h.frame, h.tile, size, rect, expected));
    }
    if (placed) {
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

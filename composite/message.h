#pragma once
// What ranks send each other during a frame. Ownership: a Message is moved into
// Transport::send and belongs to the transport until it is delivered, when it is moved into the
// receiver's handler.

#include "render/partial_image.h"

#include <cstdint>
#include <string>
#include <vector>

namespace tessera::composite {

enum class MessageKind : std::uint8_t {
    // A compositing step: the sender's accumulated image for `position`'s step `step` of `tile`.
    Composite = 1,
    // A finished tile (position 0's image) for the output rank.
    Tile = 2,
    // A finished tile already written into the output rank's frame buffer by a one-sided put:
    // carries the rect, no pixels.
    TilePlaced = 3,
    // Opacity culling: the receiver cancels its nodes of `tile` at positions
    // [position, step) (the fields are reused as the range); no pixels.
    Cancel = 4,
};

struct Message {
    MessageKind kind = MessageKind::Composite;
    std::int32_t frame = 0;
    std::int32_t tile = 0;
    std::int32_t position = 0;  // receiver's position in the tile's order (Composite)
    std::int32_t step = 0;  // receiver's step number, 1-based (Composite)
    std::int32_t source_rank = -1;
    render::PartialImage image;
};

// Byte encoding for transports that move bytes (MPI): a fixed header then the pixels.
std::vector<std::byte> encode(const Message& message);
// The size encode() would produce, without encoding.
std::size_t encoded_size(const Message& message);
// Decodes and validates a received buffer; throws std::runtime_error naming the problem (size,
// kind, rect) and `peer` for anything malformed.
Message decode(const std::byte* data, std::size_t size, int peer);

}  // namespace tessera::composite

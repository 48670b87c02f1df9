#pragma once
// What ranks send each other during a frame. Each kind carries its own typed address (which
// node, step, range or round it is for); the image travels with the kinds that have pixels.
// Ownership (as OSPRay's maml.h writes it down): a Message is moved into Transport::send and
// belongs to the transport until it is delivered, when it is moved into the receiver's handler.

#include "render/partial_image.h"

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

namespace tessera::composite {

enum class MessageKind : std::uint8_t {
    // Task scheme: the rays of a tile as the blocks in front of position BlockAddress::position
    // left them (premultiplied colour and alpha per pixel), for the rank of that position to
    // continue them there.
    Continue = 1,
    // A finished tile (position 0's image) for the output rank.
    Tile = 2,
    // A finished tile already written into the output rank's frame buffer by a one-sided put:
    // carries the rect, no pixels.
    TilePlaced = 3,
    // Task scheme, opacity culling: the rays of the tile are saturated over the blocks at the
    // positions of the PositionSpan, so the receiver does not render its blocks there. No pixels.
    Cancel = 4,
    // bsp-direct-send: the partial image of the block at BlockAddress::position of the tile,
    // for the tile's compositor.
    BlockImage = 5,
    // bsp-binary-swap: a piece of a participant's region in a round (SwapAddress).
    SwapPiece = 6,
};

// Positions [first, last) of a tile's order.
struct PositionSpan {
    std::int32_t first = 0;
    std::int32_t last = 0;
};
// The position of a block in its tile's order.
struct BlockAddress {
    std::int32_t position = 0;
};
// The binary-swap participant a piece is for, and the round (1-based).
struct SwapAddress {
    std::int32_t participant = 0;
    std::int32_t round = 0;
};

struct Message {
    MessageKind kind = MessageKind::Continue;
    std::int32_t frame = 0;
    std::int32_t tile = 0;
    std::int32_t source_rank = -1;  // set by the transport
    // The kind's address: BlockAddress (Continue, BlockImage), PositionSpan (Cancel),
    // SwapAddress (SwapPiece), none (Tile, TilePlaced). The factories below keep kind and
    // address together; encode() checks that they agree.
    std::variant<std::monostate, PositionSpan, BlockAddress, SwapAddress> address;
    render::PartialImage image;  // the pixels (none for TilePlaced and Cancel)

    static Message continuation(int frame, int tile, BlockAddress at, render::PartialImage rays);
    static Message tile_image(int frame, int tile, render::PartialImage image);
    static Message cancel(int frame, int tile, PositionSpan positions);
    static Message block_image(int frame, int tile, BlockAddress block, render::PartialImage image);
    static Message swap_piece(int frame, int tile, SwapAddress to, render::PartialImage image);

    // The address of its kind; calling the wrong one is a bug (std::bad_variant_access).
    const PositionSpan& positions() const { return std::get<PositionSpan>(address); }
    const BlockAddress& block() const { return std::get<BlockAddress>(address); }
    const SwapAddress& swap() const { return std::get<SwapAddress>(address); }
};

// True for the kinds whose bytes carry the image's pixels.
bool carries_pixels(MessageKind kind);

// Byte encoding for transports that move bytes (MPI): a fixed header (kind, frame, tile, the
// address as two integers, source rank, the image's rect), then the pixels.
std::vector<std::byte> encode(const Message& message);
// The size encode() would produce, without encoding.
std::size_t encoded_size(const Message& message);
// Decodes and validates a received buffer; throws std::runtime_error naming the problem (size,
// kind, rect) and `peer` for anything malformed.
Message decode(const std::byte* data, std::size_t size, int peer);

}  // namespace tessera::composite

// Fuzz target: decoding a message received from another rank (composite/message.h). A buffer is
// either refused with std::runtime_error naming the problem, or decodes to a message whose
// encoding has the buffer's size and decodes again to the same message (the same bytes).

#include "composite/message.h"

#include <cstdlib>
#include <stdexcept>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace tessera::composite;
    Message m;
    try {
        m = decode(reinterpret_cast<const std::byte*>(data), size, 1);
    } catch (const std::runtime_error&) {
        return 0;
    }
    if (encoded_size(m) != size) std::abort();
    const std::vector<std::byte> bytes = encode(m);
    if (bytes.size() != size) std::abort();
    const Message again = decode(bytes.data(), bytes.size(), 1);
    if (again.kind != m.kind || again.frame != m.frame || again.tile != m.tile ||
        encode(again) != bytes)
        std::abort();
    return 0;
}

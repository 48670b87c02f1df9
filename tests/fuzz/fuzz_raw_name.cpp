// Fuzz target: the Open SciVis raw-file name "name_XxYxZ_type.raw" (render/raw_volume.h). A name
// either does not parse, or parses to dims that the volume check (render::validate) accepts,
// positive and with a byte count in 64 bits, or refuses with InputError.

#include "render/raw_volume.h"
#include "runtime/input_error.h"

#include <cstdlib>
#include <string>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace tessera;
    const std::string name(reinterpret_cast<const char*>(data), size);
    try {
        const auto parsed = render::parse_raw_name(name);
        if (parsed) {
            render::VolumeDesc desc;
            desc.dims = parsed->dims;
            desc.type = parsed->type;
            render::validate(desc, name);  // what a raw volume checks before opening the file
            for (int a = 0; a < 3; ++a)
                if (parsed->dims[a] < 1) std::abort();
            if (desc.size_bytes() < 0) std::abort();
        }
    } catch (const tessera::InputError&) {
        // Dims the name spells but no machine can hold: refused with the reason.
    }
    return 0;
}

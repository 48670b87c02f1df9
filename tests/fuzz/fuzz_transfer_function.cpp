// Fuzz target: a transfer-function JSON file (cli/transfer_function_file.h). A file is either
// read, giving a function whose lookup table builds and maps every value (NaN and the
// infinities included) to an entry of the table, or refused with InputError.

#include "cli/transfer_function_file.h"
#include "render/transfer_function.h"
#include "runtime/input_error.h"
#include "tests/fuzz/fuzz_util.h"

#include <cmath>
#include <cstdlib>
#include <limits>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace tessera;
    const std::string path = fuzz::write_input("tf.json", data, size);
    try {
        const render::TransferFunction tf = cli::read_transfer_function_file(path);
        const render::TransferLut lut(tf, 0.5);
        const double lo = tf.domain_lo(), hi = tf.domain_hi();
        const float probes[] = {static_cast<float>(lo),
                                static_cast<float>(hi),
                                static_cast<float>(0.5 * lo + 0.5 * hi),
                                0.f,
                                -1e38f,
                                1e38f,
                                std::numeric_limits<float>::quiet_NaN(),
                                std::numeric_limits<float>::infinity(),
                                -std::numeric_limits<float>::infinity()};
        for (float v : probes) {
            const int i = lut.index(v);
            if (i < 0 || i >= render::TransferLut::kLutSize) std::abort();
            for (float c : lut.entry(i))
                if (!(c >= 0.f && c <= 1.f)) std::abort();  // premultiplied colour and alpha
        }
        (void)lut.is_transparent(static_cast<float>(lo), static_cast<float>(hi));
        (void)tf.max_opacity(lo, hi);
    } catch (const InputError&) {
    }
    return 0;
}

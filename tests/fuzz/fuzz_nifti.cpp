// Fuzz target: NIfTI-1 and NIfTI-2 files (read by nifticlib and checked by us:
// render/nifti_volume.h): input.nii, or input.nii.gz when the input starts with gzip's magic
// bytes, so that the inflating path is fuzzed too.
#include "render/nifti_volume.h"
#include "tests/fuzz/fuzz_volume.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const bool gzip = size >= 2 && data[0] == 0x1f && data[1] == 0x8b;
    return tessera::fuzz::fuzz_volume_file(
        data, size, gzip ? "input.nii.gz" : "input.nii", [](const std::string& path) {
            return std::make_shared<tessera::render::NiftiVolume>(path);
        });
}

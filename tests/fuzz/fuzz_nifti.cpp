// Fuzz target: NIfTI-1 and NIfTI-2 files (.nii, read by nifticlib and checked by us:
// render/nifti_volume.h).
#include "render/nifti_volume.h"
#include "tests/fuzz/fuzz_volume.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::fuzz_volume_file(data, size, "input.nii", [](const std::string& path) {
        return std::make_shared<tessera::render::NiftiVolume>(path);
    });
}

#include "cli/volume_file.h"

#include "render/bricked_volume.h"
#include "render/hdf5_volume.h"
#include "render/nifti_volume.h"
#include "render/nrrd_volume.h"
#include "runtime/check.h"

namespace tessera::cli {
namespace {
bool ends_with(const std::string& s, std::string_view suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}
}  // namespace

std::string_view to_string(VolumeFormat format) {
    switch (format) {
        case VolumeFormat::Raw:
            return "raw";
        case VolumeFormat::Nrrd:
            return "nrrd";
        case VolumeFormat::Nifti:
            return "nifti";
        case VolumeFormat::Hdf5:
            return "hdf5";
        case VolumeFormat::Bricked:
            return "bricked";
    }
    return "raw";
}

std::optional<VolumeFormat> parse_volume_format(std::string_view name) {
    for (VolumeFormat f : {VolumeFormat::Raw, VolumeFormat::Nrrd, VolumeFormat::Nifti,
                           VolumeFormat::Hdf5, VolumeFormat::Bricked}) {
        if (name == to_string(f)) return f;
    }
    return std::nullopt;
}

std::optional<VolumeFormat> format_from_path(const std::string& path) {
    if (ends_with(path, ".raw")) return VolumeFormat::Raw;
    if (ends_with(path, ".nrrd") || ends_with(path, ".nhdr")) return VolumeFormat::Nrrd;
    if (ends_with(path, ".nii") || ends_with(path, ".nii.gz")) return VolumeFormat::Nifti;
    if (ends_with(path, ".h5") || ends_with(path, ".hdf5")) return VolumeFormat::Hdf5;
    if (ends_with(path, ".tsb")) return VolumeFormat::Bricked;
    return std::nullopt;
}

std::shared_ptr<render::VolumeSource> open_volume_file(VolumeFormat format, const std::string& path,
                                                       const std::string& dataset) {
    switch (format) {
        case VolumeFormat::Nrrd:
            return std::make_shared<render::NrrdVolume>(path);
        case VolumeFormat::Nifti:
            return std::make_shared<render::NiftiVolume>(path);
        case VolumeFormat::Hdf5:
            return std::make_shared<render::Hdf5Volume>(path, dataset);
        case VolumeFormat::Bricked:
            return std::make_shared<render::BrickedVolume>(path);
        case VolumeFormat::Raw:
            break;
    }
    TESSERA_CHECK(false, "open_volume_file() of a raw file (it has no header)");
    return nullptr;
}

namespace {

class SpacedSource : public render::ForwardingSource {
  public:
    SpacedSource(std::shared_ptr<render::VolumeSource> inner, render::Vec3 spacing)
        : ForwardingSource(inner), desc_(inner->desc()) {
        desc_.spacing = spacing;
    }
    const render::VolumeDesc& desc() const override { return desc_; }
    bool has_spacing() const override { return true; }

  private:
    render::VolumeDesc desc_;
};

}  // namespace

std::shared_ptr<render::VolumeSource> with_spacing(std::shared_ptr<render::VolumeSource> source,
                                                   render::Vec3 spacing) {
    return std::make_shared<SpacedSource>(std::move(source), spacing);
}

}  // namespace tessera::cli

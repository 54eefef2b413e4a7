// The experience map: a graph of experiences (places with a metric pose) joined by
// odometric links, relaxed so that poses agree with the links. The per-agent cursor that
// dead-reckons from the current experience is in core/experience_cursor.h.
#ifndef RATSLAM_CORE_EXPERIENCE_MAP_H_
#define RATSLAM_CORE_EXPERIENCE_MAP_H_

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace ratslam {

struct Experience {
  double x = 0;  // metres, experience-map frame
  double y = 0;
  double th = 0;  // radians, (-pi, pi]
  uint32_t template_id = 0;
  double pc_x = 0;  // pose-cell peak at creation, cells
  double pc_y = 0;
  double pc_th = 0;
  std::vector<uint32_t> links_from;  // ids of links leaving this experience, creation order
  std::vector<uint32_t> links_to;    // ids of links arriving here
};

enum class LinkKind { kOdometry, kLoopClosure };

struct Link {
  uint32_t from = 0;
  uint32_t to = 0;
  double d = 0;        // metres travelled
  double heading = 0;  // direction of travel relative to from's heading
  double facing = 0;   // to's heading relative to from's heading
  double dt = 0;       // seconds of travel
  LinkKind kind = LinkKind::kOdometry;
};

// The graph. Ids are dense from 0 and never reused.
//
// Thread safety: const methods may run concurrently; mutations must not overlap any call.
class ExperienceGraph {
 public:
  uint32_t size() const { return static_cast<uint32_t>(experiences_.size()); }
  std::span<const Experience> experiences() const { return experiences_; }
  std::span<const Link> links() const { return links_; }
  const Experience& experience(uint32_t id) const { return experiences_[id]; }

  // Appends an experience (its link lists are ignored) and returns its id.
  uint32_t AddExperience(const Experience& experience);

  // Appends a link between existing experiences unless one already joins them in either
  // direction; returns its id, or nullopt for a duplicate.
  std::optional<uint32_t> AddLink(const Link& link);

  bool Linked(uint32_t a, uint32_t b) const;

  // Makes room for `experiences` and `links` in all (loading a map of known size).
  void Reserve(uint32_t experiences, uint32_t links) {
    experiences_.reserve(experiences);
    links_.reserve(links);
  }

  // OpenRatSLAM's relaxation: `loops` passes; each visits experiences in id order and
  // their outgoing links in creation order, moving both ends of every link towards
  // agreement by `correction` of the disagreement in position and heading.
  void Relax(int loops, double correction);

  // Relax's passes over the region of `region_size` experiences nearest `center` along
  // the links (followed either way, breadth first): every link with an end in it, in
  // Relax's order, the experiences outside held still. The map around thus holds the
  // region as it would over a few passes of the whole graph, where nothing far away moves
  // much, and a call costs what the region holds however large the graph. A region that
  // holds the whole connected part of the graph that `center` is in makes that part
  // Relax, bit for bit; other parts do not move. Returns whether any link was relaxed.
  bool RelaxAround(uint32_t center, uint32_t region_size, int loops, double correction);

  // The poses minimising the sum over links of the squared disagreement in heading, then
  // in position given the headings (a few Gauss-Newton steps for the wrap-around of
  // headings; positions are linear). Each connected part of the graph keeps its mean
  // position and heading, which Relax also conserves. Relax does not converge to this with
  // exp_correction 0.5 when loops disagree (each link update zeroes that link's residual:
  // cyclic projections, which settle into a cycle), so the two are compared by the error
  // of the maps they give, not pose for pose; they agree exactly when the links do.
  // Chains and dead ends are eliminated exactly and only the junctions of loop closures
  // are factorised (core/chain_reduced_laplacian.h), so a solve grows with the closures
  // more than with the graph (docs/performance.md has the figures).
  void SolveLeastSquares();

  // Rough bytes held by experiences and links.
  size_t bytes() const;

 private:
  std::vector<Experience> experiences_;
  std::vector<Link> links_;

  // Relax's working copy, kept so that a relaxation after every frame allocates only when
  // the graph has grown.
  struct RelaxPose {
    double x, y, th, cos_th, sin_th;
  };
  struct RelaxLink {
    uint32_t from, to;
    double dx, dy;  // where `to` is in from's frame: d along the link's heading
    double facing;
  };
  static RelaxPose PoseToRelax(const Experience& e);
  static RelaxLink LinkToRelax(const Link& link, uint32_t from, uint32_t to);
  // Poses from first_pinned on do not move when kPinned.
  template <bool kPinned>
  static void RelaxPasses(std::span<RelaxPose> poses, std::span<const RelaxLink> links, int loops, double correction,
                          uint32_t first_pinned);

  std::vector<RelaxPose> relax_poses_;
  std::vector<RelaxLink> relax_links_;
  // RelaxAround's search: the region's ids, and each experience's mark (the number of the
  // last search that reached it).
  std::vector<uint32_t> region_;
  std::vector<uint32_t> region_mark_;
  std::vector<uint32_t> region_local_;  // where region_mark_ is current: the index in region_
  std::vector<uint32_t> region_links_;  // ids of the links with an end in the region, in Relax's order
  uint32_t region_search_ = 0;
  uint32_t NewRegion();  // empties region_ and returns the new search's mark
};

}  // namespace ratslam

#endif  // RATSLAM_CORE_EXPERIENCE_MAP_H_

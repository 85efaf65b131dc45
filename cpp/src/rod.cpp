#include "endoarch/rod.hpp"

#include "endoarch/element.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace endoarch {

namespace {
constexpr double kPi = 3.14159265358979323846;

std::string section_label(size_t index, const Section& s) {
  std::ostringstream os;
  os << "section " << index << " (" << (s.kind == Section::Kind::Arc ? "arc" : "straight") << ")";
  return os.str();
}

void require_positive(double value, const std::string& where, const char* field, const char* unit) {
  if (!(std::isfinite(value) && value > 0.0)) {
    std::ostringstream os;
    os << where << ": " << field << " must be a finite number > 0 " << unit << ", got " << value;
    throw std::invalid_argument(os.str());
  }
}
}  // namespace

SectionStiffness section_stiffness(const Section& s) {
  const double r2 = s.radius * s.radius;
  const double area = kPi * r2;
  const double inertia = 0.25 * kPi * r2 * r2;  // second moment of area, I = pi r^4 / 4
  const double polar = 2.0 * inertia;            // J = 2 I for a circle
  const double shear_modulus = s.youngs_modulus / (2.0 * (1.0 + s.poisson_ratio));
  const double shear_area = 0.9 * area;  // Timoshenko shear coefficient of a solid circle
  SectionStiffness k;
  k.c_gamma = Vec3(s.youngs_modulus * area, shear_modulus * shear_area, shear_modulus * shear_area);
  k.c_kappa = Vec3(shear_modulus * polar, s.youngs_modulus * inertia, s.youngs_modulus * inertia);
  k.mass_per_length = s.density * area;
  k.inertia_per_length = s.density * Vec3(polar, inertia, inertia);
  return k;
}

double WireSpec::total_length() const {
  double l = 0.0;
  for (const auto& s : sections) l += s.length;
  return l;
}

void WireSpec::validate() const {
  if (sections.empty()) throw std::invalid_argument("WireSpec: sections must not be empty");
  for (size_t i = 0; i < sections.size(); ++i) {
    const Section& s = sections[i];
    const std::string where = "WireSpec " + section_label(i, s);
    require_positive(s.length, where, "length", "m");
    require_positive(s.radius, where, "radius", "m");
    require_positive(s.youngs_modulus, where, "youngs_modulus", "Pa");
    require_positive(s.density, where, "density", "kg/m^3");
    if (!(std::isfinite(s.poisson_ratio) && s.poisson_ratio > -1.0 && s.poisson_ratio < 0.5)) {
      std::ostringstream os;
      os << where << ": poisson_ratio must lie in (-1, 0.5), got " << s.poisson_ratio;
      throw std::invalid_argument(os.str());
    }
    if (s.kind == Section::Kind::Arc) {
      require_positive(s.arc_radius, where, "arc_radius", "m");
      if (!std::isfinite(s.plane_angle))
        throw std::invalid_argument(where + ": plane_angle must be finite");
    }
    if (s.num_elements < 0 || s.num_elements > kMaxElements) {
      std::ostringstream os;
      os << where << ": num_elements must lie in [0, " << kMaxElements << "], got " << s.num_elements;
      throw std::invalid_argument(os.str());
    }
  }
}

WireSpec WireSpec::jtip_paper() {
  WireSpec spec;
  spec.name = "jtip_paper";
  Section shaft;
  shaft.kind = Section::Kind::Straight;
  shaft.length = 0.4348;
  shaft.radius = 0.5 * 0.89e-3;
  shaft.youngs_modulus = 80e9;
  shaft.poisson_ratio = 0.33;
  shaft.density = 6450.0;
  Section tip = shaft;
  tip.kind = Section::Kind::Arc;
  tip.arc_radius = 0.0121;
  tip.length = 0.0121 * 0.4 * kPi;  // 72 degrees: 15.205 mm
  tip.radius = 0.5 * 0.70e-3;
  tip.youngs_modulus = 17e9;
  spec.sections = {shaft, tip};
  return spec;
}

WireSpec WireSpec::straight_sample(double length) {
  WireSpec spec;
  spec.name = "straight_sample";
  Section s;
  s.length = length;
  s.radius = 0.445e-3;
  s.youngs_modulus = 60e9;
  s.poisson_ratio = 0.33;
  s.density = 6450.0;
  spec.sections = {s};
  return spec;
}

Pose rest_pose(const WireSpec& spec, double s) {
  Pose pose;
  double start = 0.0;
  for (size_t i = 0; i < spec.sections.size(); ++i) {
    const Section& sec = spec.sections[i];
    const bool last = i + 1 == spec.sections.size();
    const double local = std::min(s - start, sec.length);
    const bool inside = s <= start + sec.length || last;
    const double t = inside ? local : sec.length;
    const Mat3 r = pose.orientation.toRotationMatrix();
    if (sec.kind == Section::Kind::Straight) {
      pose.position += t * r.col(0);
    } else {
      // Arc in the plane spanned by local x and Rx(plane_angle) y, bending about Rx(plane_angle) z.
      const Eigen::AngleAxisd plane(sec.plane_angle, Vec3::UnitX());
      const double angle = t / sec.arc_radius;
      const Vec3 offset(sec.arc_radius * std::sin(angle), sec.arc_radius * (1.0 - std::cos(angle)), 0.0);
      pose.position += r * (plane * offset);
      pose.orientation = (pose.orientation * Quat(Eigen::AngleAxisd(angle, plane * Vec3::UnitZ()))).normalized();
    }
    if (inside) return pose;
    start += sec.length;
  }
  return pose;
}

namespace {

std::vector<int> elements_per_section(const WireSpec& spec, int num_elements) {
  const size_t ns = spec.sections.size();
  std::vector<int> counts(ns, 0);
  bool all_given = true;
  long long given = 0;  // each section is within kMaxElements (validate), their sum may not be
  for (size_t i = 0; i < ns; ++i) {
    counts[i] = spec.sections[i].num_elements;
    all_given = all_given && counts[i] > 0;
    given += counts[i];
  }
  if (all_given) {
    if (given > kMaxElements) {
      std::ostringstream os;
      os << "the sections' num_elements add up to " << given << ", more than the " << kMaxElements
         << " elements a rod may have";
      throw std::invalid_argument(os.str());
    }
    return counts;
  }
  if (num_elements > kMaxElements) {
    std::ostringstream os;
    os << "num_elements must be <= " << kMaxElements << " (about 5 KB of solver memory per element), got "
       << num_elements;
    throw std::invalid_argument(os.str());
  }
  if (num_elements < static_cast<int>(ns)) {
    std::ostringstream os;
    os << "num_elements must be >= the number of sections (" << ns << ") when the sections do not "
       << "give their own element counts, got " << num_elements;
    throw std::invalid_argument(os.str());
  }
  // Largest remainder distribution proportional to length, at least one element per section.
  const double total = spec.total_length();
  const int spare = num_elements - static_cast<int>(ns);
  std::vector<double> remainder(ns);
  int used = 0;
  for (size_t i = 0; i < ns; ++i) {
    const double share = spare * spec.sections[i].length / total;
    counts[i] = 1 + static_cast<int>(std::floor(share));
    remainder[i] = share - std::floor(share);
    used += counts[i];
  }
  while (used < num_elements) {
    size_t best = 0;
    for (size_t i = 1; i < ns; ++i)
      if (remainder[i] > remainder[best]) best = i;
    ++counts[best];
    remainder[best] = -1.0;
    ++used;
  }
  return counts;
}

// Lumped mass and rotary inertia, node radius, rest strains: shared by both builders.
void finish_model(RodModel& m, const std::vector<SectionStiffness>& stiffness,
                  const std::vector<double>& radius_of_section) {
  const int ne = m.num_elements();
  m.node_mass.assign(m.num_nodes, 0.0);
  m.node_inertia.assign(m.num_nodes, Vec3::Zero());
  m.node_radius.assign(m.num_nodes, 0.0);
  for (int e = 0; e < ne; ++e) {
    ElementParams& el = m.elements[e];
    const SectionStiffness& k = stiffness[el.section];
    el.c_gamma = k.c_gamma;
    el.c_kappa = k.c_kappa;
    set_rest_strains(el, m.rest_position[e], m.rest_orientation[e], m.rest_position[e + 1],
                     m.rest_orientation[e + 1]);
    for (int node : {e, e + 1}) {
      m.node_mass[node] += 0.5 * el.rest_length * k.mass_per_length;
      m.node_inertia[node] += 0.5 * el.rest_length * k.inertia_per_length;
      m.node_radius[node] = std::max(m.node_radius[node], radius_of_section[el.section]);
    }
  }
  m.total_length = m.abscissa.back() - m.abscissa.front();
}

}  // namespace

RodModel build_rod_model(const WireSpec& spec, int num_elements) {
  spec.validate();
  const std::vector<int> counts = elements_per_section(spec, num_elements);
  RodModel m;
  std::vector<SectionStiffness> stiffness;
  std::vector<double> radii;
  double start = 0.0;
  m.abscissa.push_back(0.0);
  for (size_t i = 0; i < spec.sections.size(); ++i) {
    const Section& sec = spec.sections[i];
    stiffness.push_back(section_stiffness(sec));
    radii.push_back(sec.radius);
    for (int k = 1; k <= counts[i]; ++k) {
      const double s = start + sec.length * k / counts[i];
      ElementParams el;
      el.section = static_cast<int>(i);
      el.rest_length = s - m.abscissa.back();
      m.elements.push_back(el);
      m.abscissa.push_back(s);
    }
    start += sec.length;
  }
  m.num_nodes = static_cast<int>(m.abscissa.size());
  for (double s : m.abscissa) {
    const Pose p = rest_pose(spec, s);
    m.rest_position.push_back(p.position);
    m.rest_orientation.push_back(p.orientation);
  }
  finish_model(m, stiffness, radii);
  return m;
}

RodModel build_rod_model_from_rest_shape(const std::vector<Vec3>& positions,
                                         const std::vector<Quat>& orientations,
                                         const Section& material) {
  if (positions.size() < 2)
    throw std::invalid_argument("rest shape: at least 2 nodes are needed, got " +
                                std::to_string(positions.size()));
  if (positions.size() > static_cast<std::size_t>(kMaxElements) + 1)
    throw std::invalid_argument("rest shape: at most " + std::to_string(kMaxElements + 1) + " nodes (" +
                                std::to_string(kMaxElements) + " elements), got " + std::to_string(positions.size()));
  if (orientations.size() != positions.size())
    throw std::invalid_argument("rest shape: orientations must have one quaternion per node");
  Section probe = material;
  probe.kind = Section::Kind::Straight;
  probe.length = 1.0;
  WireSpec check;
  check.sections = {probe};
  check.validate();
  RodModel m;
  m.num_nodes = static_cast<int>(positions.size());
  m.abscissa.push_back(0.0);
  for (int i = 0; i < m.num_nodes; ++i) {
    if (!positions[i].allFinite() || !orientations[i].coeffs().allFinite())
      throw std::invalid_argument("rest shape: node " + std::to_string(i) + " is not finite");
    const double qn = orientations[i].norm();
    if (std::abs(qn - 1.0) > 1e-6)
      throw std::invalid_argument("rest shape: orientation of node " + std::to_string(i) +
                                  " is not a unit quaternion");
    m.rest_position.push_back(positions[i]);
    m.rest_orientation.push_back(orientations[i].normalized());
    if (i > 0) {
      const double l = (positions[i] - positions[i - 1]).norm();
      if (!(l > 0.0))
        throw std::invalid_argument("rest shape: nodes " + std::to_string(i - 1) + " and " +
                                    std::to_string(i) + " coincide");
      ElementParams el;
      // Rest length = arc length of the circular arc through the two end frames (exact for arcs).
      const double angle = log_quat(orientations[i - 1].conjugate() * orientations[i]).norm();
      el.rest_length = angle > 1e-9 ? l * (0.5 * angle) / std::sin(0.5 * angle) : l;
      m.elements.push_back(el);
      m.abscissa.push_back(m.abscissa.back() + el.rest_length);
    }
  }
  finish_model(m, {section_stiffness(material)}, {material.radius});
  return m;
}

RodState RodState::at_rest(const RodModel& model) {
  RodState s;
  s.position = model.rest_position;
  s.orientation = model.rest_orientation;
  s.velocity.assign(model.num_nodes, Vec3::Zero());
  s.angular_velocity.assign(model.num_nodes, Vec3::Zero());
  s.time = 0.0;
  return s;
}

}  // namespace endoarch

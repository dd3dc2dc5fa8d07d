; Briefcase (ADL): carry o1 and o3 to the office, leave o2 at home, then finish at the office.
(define (problem briefcase-3) (:domain briefcase)
  (:objects home office - location o1 o2 o3 - portable)
  (:init (at-b home) (at o1 home) (at o2 home) (at o3 home))
  (:goal (and (done) (at o1 office) (at o2 home) (at o3 office))))

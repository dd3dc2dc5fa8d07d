; A small logistics problem for `cargo xtask plan` (with the metric: fly 5, drive 2, load and
; unload 1). Two cities, each with an airport and a post office.
(define (problem logistics-2c-4pkg) (:domain logistics)
  (:objects c1 c2 - city
            apt1 apt2 - airport
            po1 po2 - location
            t1 t2 - truck
            a1 - airplane
            p1 p2 p3 p4 - package)
  (:init (in-city apt1 c1) (in-city po1 c1) (in-city apt2 c2) (in-city po2 c2)
         (at t1 po1) (at t2 apt2) (at a1 apt1)
         (at p1 po1) (at p2 apt1) (at p3 po2) (at p4 apt2)
         (= (total-cost) 0))
  (:goal (and (at p1 po2) (at p2 apt2) (at p3 po1) (at p4 po2)))
  (:metric minimize (total-cost)))

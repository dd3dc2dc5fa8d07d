; The Sussman anomaly: c is on a; the goal tower is a on b on c. Optimal: 6 steps.
(define (problem sussman) (:domain blocksworld) (:objects a b c)
  (:init (on c a) (ontable a) (ontable b) (clear c) (clear b) (handempty))
  (:goal (and (on a b) (on b c))))
